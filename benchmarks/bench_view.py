"""``.rrd`` writing against log loading (issue 7; figures in docs/benchmarks.md).

Writes (or reuses) a log of >= 1M vote and output messages (the generator of
``bench_reader.py``), then times in the same run ``recorders.reader.load()`` and
``analyzers.rerun_view.write_rrd()`` of the loaded log, and prints the ratio (target: the
.rrd in at most twice the load time).

    python benchmarks/bench_view.py [--messages N] [--log PATH]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_reader import write_big_log

from analyzers.rerun_view import write_rrd
from recorders.reader import load


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=1_000_000)
    ap.add_argument("--log", type=Path, default=None, help="reuse or create this log")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bbs-bench-view-"))
    path = args.log or tmp / "big.mcap"
    if not path.exists():
        write_big_log(path, args.messages)
    load(path)  # warm the page cache and imports
    t0 = time.perf_counter()
    log = load(path)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    entities = write_rrd(log, tmp / "big.rrd")
    t_rrd = time.perf_counter() - t0
    n = log.votes.height + log.outputs.height
    size = (tmp / "big.rrd").stat().st_size / 1e6
    print(f"messages {n:,} (votes {log.votes.height:,}, outputs {log.outputs.height:,})")
    print(f"load      : {t_load:7.3f} s")
    print(f"write rrd : {t_rrd:7.3f} s  ({len(entities)} entities, {size:.1f} MB)")
    print(f"ratio     : {t_rrd / t_load:7.2f}x the load time (target <= 2)")


if __name__ == "__main__":
    main()
