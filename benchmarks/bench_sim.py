"""Benchmark: how much faster than real time the boat simulation runs.

    python benchmarks/bench_sim.py [--scenario default] [--seeds 5] [--policy weighted]

Runs the scenario for each seed with no sink (the pure simulation and runtime cost) and with
a MemorySink (every reading, vote, output and snapshot kept), and prints the simulated time,
the wall time and their ratio.
"""

from __future__ import annotations

import argparse
import time

from bbs_replay import MemorySink
from bbs_replay.sim import load_scenario, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--policy", default="weighted")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    print(f"scenario {sc.name!r}, policy {args.policy!r}, seeds 0..{args.seeds - 1}")
    for label, with_sink in (("no sink", False), ("MemorySink", True)):
        sim_ns = 0
        wall = 0.0
        events = 0
        for seed in range(args.seeds):
            sinks = [MemorySink()] if with_sink else []
            t0 = time.perf_counter()
            s = simulate(sc, seed=seed, policy=args.policy, sinks=sinks)
            wall += time.perf_counter() - t0
            sim_ns += s.end_ns
            events += s.readings + s.votes + s.outputs
        sim_s = sim_ns / 1e9
        print(
            f"{label:>10}: {sim_s:7.1f} s simulated in {wall:5.2f} s wall "
            f"({sim_s / args.seeds:.1f} s per run, {wall / args.seeds:.2f} s wall per run): "
            f"{sim_s / wall:6.0f}x real time, {events / wall:,.0f} readings+votes+outputs/s"
        )


if __name__ == "__main__":
    main()
