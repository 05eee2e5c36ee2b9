"""Re-fusion speed: every engine against the per-tick Python loop, policy by policy.

Builds a synthetic vote stream of at least 1 million votes (two effectors, six behaviors at
rates from 2 to 100 Hz, priorities including 0 and p_max, supersede on), prepares it once,
then, for every built-in policy with a batch form (all but ``twist_mux``, which reads
triggers and sensor readings), and ``weighted`` with supersede off, in the same run:

- ``batch``: the policy's compiled batch form (``replay_log(..., engine="batch")`` from the
  prepared log), median of ``--repeats``;
- ``loop``: the baseline, the ``live`` engine: the live effector's own per-tick loop (a
  ``LiveSet`` fed the arrived votes, the policy's Python function), on the first
  ``--baseline-votes`` votes of the same stream (it is slow: damn takes minutes per
  million); rates are per vote, so the ratio is that of votes/s.

Both results are checked bit for bit on the baseline's votes. Then a user's own policy
(``weighted``'s function wrapped as a plain ``Policy``, no batch form) through the
``generic`` engine against the same loop, and the preparation (``prepare``) once. With
``--compile`` it also times numba's compilation of every kernel, in a fresh process with
an empty cache, against a second process that loads them from that cache.

Run: ``python benchmarks/bench_replay.py [--votes N] [--baseline-votes M] [--repeats K]
[--compile] [--json]``. Targets (issue 17): weighted >= 15M votes/s (also supersede off),
every other built-in >= 5M votes/s, a user's policy >= 1M votes/s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import polars as pl

from bbs_replay.policies import Policy, available, get_policy
from bbs_replay.replay import WhatIf, prepare, replay_log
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


def median_of(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def same(a: dict, b: dict) -> bool:
    return all(
        a[e].value.tobytes() == b[e].value.tobytes()
        and a[e].mode.tolist() == b[e].mode.tolist()
        and a[e].winner == b[e].winner
        and a[e].n_live.tolist() == b[e].n_live.tolist()
        and a[e].clamped.tolist() == b[e].clamped.tolist()
        for e in a
    )


def compile_times() -> dict[str, float]:
    """numba's compile time of every kernel (a fresh cache) and the cached load, each in a
    new process: the first replay of every policy after the import."""
    code = (
        "import sys,time; sys.path.insert(0, 'benchmarks'); from bench_replay import *; "
        "log = synthetic_log(20000); from bbs_replay.policies import available; "
        "t0 = time.perf_counter(); "
        "[replay_log(log, p, engine='batch') for p in available() if p.batch]; "
        "from analyzers.report import build_report; build_report(log); "
        "print(time.perf_counter() - t0)"
    )
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for key in ("compile_s", "cached_s"):
            run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True)  # fmt: skip
            out[key] = round(float(run.stdout.split()[-1]), 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--votes", type=int, default=1_000_000)
    ap.add_argument("--baseline-votes", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--compile", action="store_true", help="also time numba's compilation")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    log = synthetic_log(args.votes)
    small = synthetic_log(args.baseline_votes)
    n, n_small = log.votes.height, small.votes.height
    t0 = time.perf_counter()
    prep = prepare(log)
    t_prep = time.perf_counter() - t0
    prep_small = prepare(small)
    off = prepare(log, WhatIf(supersede=False))
    off_small = prepare(small, WhatIf(supersede=False))
    cases = [(p.name, p, prep, prep_small) for p in available() if p.batch is not None]
    cases.insert(1, ("weighted, supersede off", get_policy("weighted"), off, off_small))
    for _, pol, pp, _ in cases:  # load (or compile) the kernels before timing
        replay_log(log, pol, engine="batch", prepared=pp)
    rows = []
    for name, pol, pp, ps in cases:
        t_batch, _ = median_of(
            lambda pol=pol, pp=pp: replay_log(log, pol, engine="batch", prepared=pp),
            args.repeats)  # fmt: skip
        t_loop, loop = best_of(
            lambda pol=pol, ps=ps: replay_log(small, pol, engine="live", prepared=ps), 1)
        check = replay_log(small, pol, engine="batch", prepared=ps)
        rows.append({"policy": name, "engine": "batch", "s": round(t_batch, 4),
                     "votes_per_s": round(n / t_batch), "loop_votes_per_s": round(n_small / t_loop),
                     "speedup": round((n / t_batch) / (n_small / t_loop), 1),
                     "bit_identical": same(check, loop)})  # fmt: skip
    user = Policy("user_weighted", get_policy("weighted").fuse, "a user's own policy")
    t_gen, _ = median_of(lambda: replay_log(log, user, engine="generic", prepared=prep),
                         max(1, args.repeats // 2))  # fmt: skip
    t_loop, loop = best_of(lambda: replay_log(small, user, engine="live", prepared=prep_small), 1)
    check = replay_log(small, user, engine="generic", prepared=prep_small)
    rows.append({"policy": "a user's policy (weighted's function)", "engine": "generic",
                 "s": round(t_gen, 4), "votes_per_s": round(n / t_gen),
                 "loop_votes_per_s": round(n_small / t_loop),
                 "speedup": round((n / t_gen) / (n_small / t_loop), 1),
                 "bit_identical": same(check, loop)})  # fmt: skip
    fig: dict = {"votes": n, "ticks": log.outputs.height, "baseline_votes": n_small,
                 "prepare_s": round(t_prep, 4), "rows": rows}  # fmt: skip
    if args.compile:
        fig |= compile_times()
    if args.json:
        print(json.dumps(fig))
    else:
        print(f"votes {n:,}  ticks {fig['ticks']:,}  (baseline loop on {n_small:,} votes); "
              f"prepare {t_prep:.3f} s")
        print(f"{'policy':40s} {'engine':8s} {'time s':>8s} {'M votes/s':>10s} "
              f"{'loop M/s':>9s} {'ratio':>7s}  bits")
        for r in rows:
            print(f"{r['policy']:40s} {r['engine']:8s} {r['s']:8.3f} "
                  f"{r['votes_per_s'] / 1e6:10.2f} {r['loop_votes_per_s'] / 1e6:9.2f} "
                  f"{r['speedup']:6.1f}x  {'same' if r['bit_identical'] else 'DIFFER'}")
        if args.compile:
            print(f"numba: first replays of every policy and a report compile in "
                  f"{fig['compile_s']} s with an empty cache, {fig['cached_s']} s cached")
    if not all(r["bit_identical"] for r in rows):
        raise SystemExit("an engine and the loop differ")


if __name__ == "__main__":
    main()
