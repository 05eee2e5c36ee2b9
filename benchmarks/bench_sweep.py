"""Benchmark: sweep throughput on 1 and 2 local workers, and the Dask path's per-run overhead.

    python benchmarks/bench_sweep.py [--runs 24] [--tiny 200] [--repeats 2] [--no-dask]

1. Runs/s of ``run_sweep`` (whole default runs, influence columns on, rows to Parquet) on a
   local pool of 1 and of 2 worker processes, best of ``--repeats``, with the fork server
   warmed first; the ratio (target: 2 workers >= 1.7x one).
2. The per-run overhead of a Dask ``LocalCluster`` (2 worker processes, 1 thread each)
   against the local pool of 2, on ``--tiny`` runs of 1 ms simulated (so the run itself
   costs almost nothing): (wall on Dask - wall on the pool) / runs; and the runs/s of whole
   runs on that cluster.

Each sweep writes into a fresh temporary folder, so no run is skipped as done.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from bbs_replay.fleet import DaskPool, Grid, InProcess, LocalPool, run_sweep
from bbs_replay.fleet.execute import Executor
from bbs_replay.sim import load_scenario

BUSY: dict[float, float] = {}  # sweep wall -> sum of the runs' own wall times / sweep wall
CPU: dict[float, float] = {}  # sweep wall -> the runs' CPU time / their own wall time


def timed(grid: Grid, executor: Executor, root: Path) -> float:
    out = Path(tempfile.mkdtemp(dir=root))
    t0 = time.perf_counter()
    res = run_sweep(grid, out, executor)
    wall = time.perf_counter() - t0
    assert res.ran == res.total and res.errors == 0, (res.ran, res.total, res.errors)
    BUSY[wall] = sum(r["wall_s"] for r in res.rows) / wall
    CPU[wall] = sum(r["cpu_s"] for r in res.rows) / sum(r["wall_s"] for r in res.rows)
    return wall


def best(grid: Grid, workers: int, repeats: int, root: Path) -> float:
    return min(timed(grid, LocalPool(workers), root) for _ in range(repeats))


def load() -> str:
    return "load average {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24, help="whole runs per throughput sweep")
    ap.add_argument("--tiny", type=int, default=200, help="tiny runs for the Dask overhead")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()
    sc = load_scenario("default")
    whole = Grid.build(sc, list(range(args.runs)), ["weighted"])
    tiny = Grid.build(sc, list(range(args.tiny)), ["weighted"], (), 1_000_000)
    print(f"{os.cpu_count()} cores; default scenario, policy weighted; {load()}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        timed(Grid.build(sc, [0, 1], ["weighted"], (), 1_000_000), LocalPool(2), root)  # warm
        serial = timed(whole, InProcess(), root)
        print(f"in this process : {args.runs / serial:5.2f} runs/s ({serial:.2f} s)")
        walls = {}
        for n in (1, 2):
            walls[n] = best(whole, n, args.repeats, root)
            print(
                f"local pool of {n} : {args.runs / walls[n]:5.2f} runs/s ({walls[n]:.2f} s; "
                f"runs in flight on average {BUSY[walls[n]]:.2f}, each on the CPU "
                f"{100 * CPU[walls[n]]:.0f}% of its wall time; {load()})"
            )
        print(f"2 workers / 1   : {walls[1] / walls[2]:.2f}x (target >= 1.7x)")
        if args.no_dask:
            return
        import distributed

        local_tiny = min(timed(tiny, LocalPool(2), root) for _ in range(args.repeats))
        with distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            addr = cluster.scheduler_address
            timed(Grid.build(sc, [0, 1], ["weighted"], (), 1_000_000), DaskPool(addr), root)
            dask_tiny = min(timed(tiny, DaskPool(addr), root) for _ in range(args.repeats))
            dask_whole = min(timed(whole, DaskPool(addr), root) for _ in range(args.repeats))
        per_run = (dask_tiny - local_tiny) / args.tiny
        print(
            f"tiny runs ({args.tiny}): local pool of 2 {local_tiny / args.tiny * 1e3:.2f} ms/run,"
            f" Dask LocalCluster(2) {dask_tiny / args.tiny * 1e3:.2f} ms/run: "
            f"Dask overhead {per_run * 1e3:+.2f} ms per run"
        )
        print(
            f"whole runs on Dask LocalCluster(2): {args.runs / dask_whole:5.2f} runs/s "
            f"({dask_whole:.2f} s; local pool of 2: {walls[2]:.2f} s)"
        )


if __name__ == "__main__":
    main()
