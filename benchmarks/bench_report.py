"""``bbs report`` speed against loading the log (issue 17: report <= 1.5x load).

Builds the synthetic vote stream of ``bench_replay.py`` (at least 1 million votes: two
effectors at 50 Hz, six behaviors at 2 to 100 Hz, priorities including 0 and p_max), fuses
it with ``weighted`` for the effector outputs, writes it to an MCAP file with
``recorders.recorder.McapRecorder`` (or reuses ``--log``), then times, in the same run and
on the same file:

- ``load``: ``recorders.reader.load(path)``;
- ``report``: ``analyzers.report.build_report(log)``, the whole report ``bbs report``
  prints: influence rows with leave-one-out and exact Shapley values, effector statistics,
  legs and the seed-claim analysis (consume_once, weighted_accumulate, weighted);
- ``render``: the text rendering of it.

Load and report alternate, ``--repeats`` rounds (the machine is shared: a figure is only
ever compared with its baseline measured next to it); prints the median of each, the median
of the per-round ratios and the ratio of the best times, and exits non-zero when the median
ratio exceeds 1.5x. The first round (numba's kernels loading from their cache, or compiling
in a fresh environment) is not counted; its time is printed.

    python benchmarks/bench_report.py [--votes N] [--log PATH] [--repeats K] [--json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from analyzers.render import render
from analyzers.report import build_report
from bbs_replay import EffectorOutput, Mode, RunSummary, Vote
from bbs_replay.replay import replay_log
from bbs_replay.sinks import RunInfo
from recorders.reader import load
from recorders.recorder import McapRecorder

TARGET = 1.5


def _bench_replay() -> Any:
    spec = importlib.util.spec_from_file_location(
        "bench_replay", Path(__file__).with_name("bench_replay.py")
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def write_log(path: Path, n_votes: int) -> int:
    """The synthetic run with real ``weighted`` outputs, recorded; returns the vote count."""
    log = _bench_replay().synthetic_log(n_votes)
    cfg = log.config
    fused = replay_log(log, "weighted", engine="batch")
    info = RunInfo("bench", cfg.policy, cfg.p_max, cfg.supersede, cfg.seed, cfg.duration_ns,
                   cfg.agent)  # fmt: skip
    rec = McapRecorder(path)
    rec.start(info)
    v = log.votes
    votes = zip(v["behavior"].to_list(), v["effector"].to_list(), v["value"].to_list(),
                v["priority"].to_list(), v["lifetime_ns"].to_list(), v["cast_ns"].to_list(),
                v["arrival_ns"].to_list(), v["seq"].to_list(), strict=True)  # fmt: skip
    outs = []
    for eff, rep in fused.items():
        for t, x, m, n, w, c in zip(rep.t_ns.tolist(), rep.value.tolist(), rep.mode.tolist(),
                                    rep.n_live.tolist(), rep.winner, rep.clamped.tolist(),
                                    strict=True):  # fmt: skip
            outs.append((t, eff, x, m, n, w, c))
    outs.sort(key=lambda o: o[0])  # ticks after the arrivals at the same time
    k = 0
    for b, e, x, p, life, cast, arr, seq in votes:
        while k < len(outs) and outs[k][0] < arr:
            t, eff, val, m, n, w, c = outs[k]
            rec.output(EffectorOutput(eff, t, val, Mode(m), n, w, c))
            k += 1
        rec.vote(Vote(b, e, x, p, life, cast, arr, seq))
    for t, eff, val, m, n, w, c in outs[k:]:
        rec.output(EffectorOutput(eff, t, val, Mode(m), n, w, c))
    rec.finish(RunSummary(end_ns=cfg.duration_ns, votes=v.height, outputs=len(outs)))
    return int(v.height)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--votes", type=int, default=1_000_000)
    ap.add_argument("--log", type=Path, default=None, help="reuse (or write) this .mcap")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    tmp = None
    path = args.log
    if path is None:
        tmp = tempfile.TemporaryDirectory()
        path = Path(tmp.name) / "bench_report.mcap"
    if not path.exists():
        t0 = time.perf_counter()
        write_log(path, args.votes)
        if not args.json:
            print(f"wrote {path} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    t0 = time.perf_counter()
    log = load(path)
    t_first_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    render(build_report(log))
    t_first = time.perf_counter() - t0
    loads, reports, renders, cpu_ratios = [], [], [], []
    for _ in range(args.repeats):  # interleaved: load, report, load, report, ...
        t0, c0 = time.perf_counter(), time.process_time()
        log = load(path)
        loads.append(time.perf_counter() - t0)
        c_load = time.process_time() - c0
        t0, c0 = time.perf_counter(), time.process_time()
        rep = build_report(log)
        t1 = time.perf_counter()
        render(rep)
        reports.append(t1 - t0)
        renders.append(time.perf_counter() - t1)
        cpu_ratios.append((time.process_time() - c0) / c_load)
    ratios = [(r + x) / ld for ld, r, x in zip(loads, reports, renders, strict=True)]
    ratio = statistics.median(ratios)
    t_load, t_report, t_render = (statistics.median(x) for x in (loads, reports, renders))
    shapley_ok = all(r["shapley_mean"] is not None for r in rep["rows"])
    fig = {
        "votes": log.votes.height,
        "ticks": log.outputs.height,
        "behaviors": len(np.unique(log.votes["behavior"].to_numpy())),
        "rounds": args.repeats,
        "load_s": round(t_load, 4),
        "report_s": round(t_report, 4),
        "render_s": round(t_render, 4),
        "ratio": round(ratio, 2),
        "ratio_of_best": round((min(reports) + min(renders)) / min(loads), 2),
        "ratios": [round(r, 2) for r in ratios],
        "cpu_ratio": round(statistics.median(cpu_ratios), 2),
        "first_round_s": round(t_first, 3),
        "first_load_s": round(t_first_load, 3),
        "target": TARGET,
        "shapley_exact": shapley_ok,
    }
    if args.json:
        print(json.dumps(fig))
    else:
        print(f"votes {fig['votes']:,}  ticks {fig['ticks']:,}  (file {path.stat().st_size:,} B)")
        print(f"medians of {args.repeats} interleaved rounds (first round {t_first:.2f} s, "
              "not counted)")
        print(f"load (recorders.reader.load): {t_load:8.3f} s")
        print(f"report (build_report)       : {t_report:8.3f} s")
        print(f"render (text)               : {t_render:8.3f} s")
        print(f"report+render / load        : {ratio:8.2f}x  median of the rounds' ratios "
              f"{fig['ratios']}; of the best times {fig['ratio_of_best']}x "
              f"(target <= {TARGET:g}x)")
        print(f"the same in CPU time (all threads) : {fig['cpu_ratio']:.2f}x")
    if tmp is not None:
        tmp.cleanup()
    if ratio > TARGET:
        raise SystemExit(f"the report took {ratio:.2f}x the load time (target {TARGET:g}x)")


if __name__ == "__main__":
    main()
