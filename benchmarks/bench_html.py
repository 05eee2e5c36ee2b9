"""``bbs report --format html`` against ``--format json`` on the demo log (issue 18: the
page is written in under 2x the time of the JSON).

Records the default scenario (seed 0, the log ``bbs demo`` writes) or reuses ``--log``, then
runs each command as a user would (a fresh ``bbs`` process each time, so matplotlib's import
counts), the two in turn ``--repeats`` times so that both see the same load on a shared
machine, and prints the best wall and CPU times of each and their ratios (CPU time is the
steadier figure on a shared machine) and the median of the rounds' wall ratios; exits
non-zero when the HTML's best wall time is 2x the JSON's or more.

    python benchmarks/bench_html.py [--log PATH] [--repeats K] [--policy P ...] [--json]
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def bbs() -> list[str]:
    exe = Path(sys.executable).with_name("bbs")
    return [str(exe)] if exe.exists() else [shutil.which("bbs") or "bbs"]


def timed(cmd: list[str]) -> tuple[float, float]:
    """The wall time and the CPU time (user + system) of one run."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, default=None)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--policy", action="append", default=[])
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = args.log or Path(tmp) / "run.mcap"
        if args.log is None:
            subprocess.run([*bbs(), "record", "-o", str(log), "--seed", "0"], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        extra = [a for p in args.policy for a in ("--policy", p)]
        base = [*bbs(), "report", str(log), *extra]
        rounds = [(timed([*base, "--format", "json", "-o", f"{tmp}/r.json"]),
                   timed([*base, "--format", "html", "-o", f"{tmp}/r.html"]))
                  for _ in range(args.repeats)]  # fmt: skip
        size = Path(f"{tmp}/r.html").stat().st_size
    j_wall, j_cpu = (min(j[i] for j, _ in rounds) for i in (0, 1))
    h_wall, h_cpu = (min(h[i] for _, h in rounds) for i in (0, 1))
    ratio, cpu_ratio = h_wall / j_wall, h_cpu / j_cpu
    round_ratio = statistics.median(h[0] / j[0] for j, h in rounds)
    figures = {"json_s": j_wall, "html_s": h_wall, "ratio": ratio, "json_cpu_s": j_cpu,
               "html_cpu_s": h_cpu, "cpu_ratio": cpu_ratio, "round_ratio_median": round_ratio,
               "html_bytes": size}  # fmt: skip
    if args.json:
        print(json.dumps(figures))
    else:
        print("                          wall s   cpu s")
        print(f"bbs report --format json : {j_wall:6.2f}  {j_cpu:6.2f}")
        print(f"bbs report --format html : {h_wall:6.2f}  {h_cpu:6.2f}  ({size / 1e3:.0f} kB)")
        print(f"ratio                    : {ratio:6.2f}x {cpu_ratio:6.2f}x (target: under 2x)")
        print(f"median of the rounds     : {round_ratio:6.2f}x (wall, {args.repeats} rounds)")
    if ratio >= 2.0:
        sys.exit(1)


if __name__ == "__main__":
    main()
