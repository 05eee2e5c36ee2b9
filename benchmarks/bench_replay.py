"""Re-fusion speed: the batch ``weighted`` engine against a per-tick Python loop.

Builds a synthetic vote stream of at least 1 million votes (two effectors, six behaviors at
rates from 2 to 100 Hz, priorities including 0 and p_max, supersede on), then re-fuses it:

- ``batch``: ``bbs_replay.replay.replay_log(..., engine="batch")``;
- ``loop``: the generic engine: a straightforward per-tick loop that feeds a ``LiveSet`` and
  calls the registered ``weighted`` policy, the code the live effector runs.

Prints votes/s for both, their ratio, and checks that both give the same bits.
Run: ``python benchmarks/bench_replay.py [--votes N]`` (targets: batch >= 5M votes/s and
>= 10x the loop).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import polars as pl

from bbs_replay.replay import replay_log
from bbs_replay.runlog import OUTPUT_SCHEMA, RunConfig, RunLog, events_frame, votes_frame

NS = 1_000_000_000
P_MAX = 100.0
BEHAVIORS = {  # name: (rate Hz, lifetime s)
    "avoid": (100.0, 0.05),
    "track": (50.0, 0.1),
    "keep": (20.0, 0.3),
    "cruise": (10.0, 0.5),
    "dock": (5.0, 1.0),
    "wander": (2.0, 2.0),
}
EFFECTORS = {"speed": 50.0, "turn_rate": 50.0}


def synthetic_log(n_votes: int, seed: int = 0) -> RunLog:
    rng = np.random.default_rng(seed)
    per_second = sum(r for r, _ in BEHAVIORS.values()) * len(EFFECTORS)
    duration_s = n_votes / per_second
    cols: dict[str, list[np.ndarray]] = {k: [] for k in
                                         ("effector", "behavior", "arrival_ns", "lifetime_ns",
                                          "value", "priority")}  # fmt: skip
    for eff in EFFECTORS:
        for b, (rate, life) in BEHAVIORS.items():
            n = int(duration_s * rate)
            t = (np.arange(n) * (NS / rate)).astype(np.int64) + rng.integers(0, 1_000_000, n)
            prio = (
                rng.choice([0.0, 1.0, 5.0, 20.0, P_MAX], size=n, p=[0.2, 0.3, 0.3, 0.19, 0.01])
                if b != "wander"
                else np.zeros(n)
            )
            cols["effector"].append(np.full(n, eff, dtype=object))
            cols["behavior"].append(np.full(n, b, dtype=object))
            cols["arrival_ns"].append(t)
            cols["lifetime_ns"].append(np.full(n, int(life * NS), dtype=np.int64))
            cols["value"].append(rng.normal(0, 1, n))
            cols["priority"].append(prio)
    flat = {k: np.concatenate(v) for k, v in cols.items()}
    order = np.lexsort((flat["behavior"].astype(str), flat["arrival_ns"]))
    flat = {k: v[order] for k, v in flat.items()}
    flat["seq"] = np.arange(len(order), dtype=np.int64)
    flat["cast_ns"] = flat["arrival_ns"]
    votes = votes_frame({k: v.tolist() if v.dtype == object else v for k, v in flat.items()})
    ticks = []
    for eff, rate in EFFECTORS.items():
        t = (np.arange(int(duration_s * rate)) * (NS / rate)).astype(np.int64)
        ticks.append(pl.DataFrame({"effector": [eff] * len(t), "t_ns": t}))
    outputs = pl.concat(ticks).with_columns(
        value=pl.lit(0.0), mode=pl.lit("IDLE"), n_live=pl.lit(0, pl.Int64),
        winner=pl.lit(None, pl.Utf8), clamped=pl.lit(False),
    ).select(list(OUTPUT_SCHEMA)).sort("t_ns", maintain_order=True)  # fmt: skip
    agent = {"p_max": P_MAX, "components": [
        *({"name": b, "kind": "behavior", "period_ns": int(NS / r), "phase_ns": 0}
          for b, (r, _) in BEHAVIORS.items()),
        *({"name": e, "kind": "effector", "period_ns": int(NS / r), "phase_ns": 0,
           "lo": -3.0, "hi": 3.0, "idle": {"rule": "hold", "value": 0.0}}
          for e, r in EFFECTORS.items()),
    ]}  # fmt: skip
    config = RunConfig("1", "bench", "weighted", P_MAX, True, seed, "", agent,
                       int(duration_s * NS))  # fmt: skip
    return RunLog(
        config,
        votes,
        outputs,
        events_frame({k: [] for k in ("t_ns", "kind", "component", "detail")}),
    )


def best_of(fn, repeat: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--votes", type=int, default=1_000_000)
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    log = synthetic_log(args.votes)
    n = log.votes.height
    t_batch, batch = best_of(lambda: replay_log(log, "weighted", engine="batch"), 3)
    t_loop, loop = best_of(lambda: replay_log(log, "weighted", engine="generic"), 1)
    equal = all(
        batch[e].value.tobytes() == loop[e].value.tobytes()  # type: ignore[index]
        and batch[e].mode.tolist() == loop[e].mode.tolist()  # type: ignore[index]
        and batch[e].winner == loop[e].winner  # type: ignore[index]
        for e in EFFECTORS
    )
    ticks = log.outputs.height
    fig = {
        "votes": n,
        "ticks": ticks,
        "batch_s": round(t_batch, 4),
        "loop_s": round(t_loop, 4),
        "batch_votes_per_s": round(n / t_batch),
        "loop_votes_per_s": round(n / t_loop),
        "speedup": round(t_loop / t_batch, 1),
        "bit_identical": equal,
    }
    if args.json:
        print(json.dumps(fig))
    else:
        print(f"votes {n:,}  ticks {ticks:,}")
        print(f"batch weighted : {t_batch:8.3f} s  {n / t_batch / 1e6:6.2f} M votes/s")
        print(f"per-tick loop  : {t_loop:8.3f} s  {n / t_loop / 1e6:6.2f} M votes/s")
        print(f"speedup        : {t_loop / t_batch:8.1f}x   bit-identical: {equal}")
    if not equal:
        raise SystemExit("batch and loop results differ")


if __name__ == "__main__":
    main()
