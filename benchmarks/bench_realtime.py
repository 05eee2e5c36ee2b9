"""Benchmark: real-time runs. Tick lateness of the executor, and the non-blocking recorder's
throughput, idle and under CPU load.

    python benchmarks/bench_realtime.py [--seconds 5] [--burners 2] [--messages 300000]

1. **Tick lateness.** The boat (default scenario) runs in real time for ``--seconds`` through
   ``bbs_replay.realtime`` into a ``ThreadedRecorder``; for every effector tick and sensor or
   behavior activation the executor measures how long after its due time it started. Printed:
   median and p99 per kind, deadline misses and drops; once on an idle machine and once with
   ``--burners`` processes spinning on the CPU (a 2-core machine is then oversubscribed).
2. **Recorder throughput.** ``--messages`` votes and outputs are pushed as fast as one thread
   can into a ``ThreadedRecorder`` (queue large enough to drop nothing) and, for comparison,
   into a plain ``McapRecorder`` called inline: the mean cost per call on the producer's
   thread and the worst single vote+output pair (what a component can be made to wait: a
   chunk's compression and write, inline), and the messages per second to a finished file.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from bbs_replay import Agent, Effector, EffectorOutput, Mode, RunInfo, RunSummary, Vote, hz
from bbs_replay.realtime import RealTimeRunner
from bbs_replay.sim import build, load_scenario
from recorders.recorder import McapRecorder
from recorders.threaded import ThreadedRecorder


def _spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        sum(i * i for i in range(10_000))


@contextmanager
def burners(n: int, seconds: float) -> Iterator[None]:
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_spin, args=(seconds,)) for _ in range(n)]
    for p in procs:
        p.start()
    time.sleep(0.5 if n else 0.0)  # let them start spinning
    try:
        yield
    finally:
        for p in procs:
            p.terminate()
            p.join()


def pct(xs: list[int], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))] / 1e6 if s else float("nan")


def lateness(seconds: float, n_burners: int, tmp: Path) -> None:
    setup = build(load_scenario("default"), seed=0)
    rec = ThreadedRecorder(tmp / f"rt{n_burners}.mcap", geometry=setup.world.geometry())
    runner = RealTimeRunner(
        setup.agent, sinks=[rec], world=setup.world, seed=0,
        physics_period_ns=setup.physics_period_ns, scenario=setup.scenario.text,
    )  # fmt: skip
    with burners(n_burners, seconds + 5):
        summary = runner.run(round(seconds * 1e9))
    kinds = {
        "effector ticks": list(setup.agent.effectors),
        "behavior starts": list(setup.agent.behaviors),
        "sensor samples": list(setup.agent.sensors),
    }
    label = f"{n_burners} burner(s)" if n_burners else "idle"
    misses, dropped = summary.deadline_misses, sum(summary.dropped.values())
    print(f"  {label}: {summary.outputs} outputs, {summary.votes} votes, "
          f"{sum(misses.values())} deadline misses {dict(misses) or ''}, "
          f"{dropped} dropped")  # fmt: skip
    for kind, names in kinds.items():
        xs = [x for n in names for x in runner.lateness.by_component.get(n, ())]
        print(f"    {kind:>16}: n={len(xs):5d}  median {pct(xs, 0.5):6.3f} ms  "
              f"p99 {pct(xs, 0.99):7.3f} ms  max {pct(xs, 1.0):7.3f} ms")  # fmt: skip


def throughput(n: int, n_burners: int, tmp: Path) -> None:
    agent = Agent().add(Effector("speed", hz(10)))
    info = RunInfo("bench", "weighted", 100.0, True, 0, n, agent.describe(), clock="wall")
    votes = [Vote("cruise", "speed", 0.5 + i % 7, 1.0, 10**8, i, i, i) for i in range(n // 2)]
    outs = [EffectorOutput("speed", i, 0.5, Mode.FUSED, 1, None, False) for i in range(n // 2)]
    label = f"{n_burners} burner(s)" if n_burners else "idle"
    old = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # as RealTimeRunner sets it during a run
    with burners(n_burners, 60):
        for name in ("ThreadedRecorder", "McapRecorder inline"):
            path = tmp / "tp.mcap"
            if name == "ThreadedRecorder":
                rec: ThreadedRecorder | McapRecorder = ThreadedRecorder(path, queue_size=n + 10)
            else:
                rec = McapRecorder(path)
            rec.start(info)
            worst = 0
            clock = time.perf_counter_ns
            t0 = time.perf_counter()
            for v, o in zip(votes, outs, strict=True):
                c0 = clock()
                rec.vote(v)
                rec.output(o)
                c1 = clock() - c0
                if c1 > worst:
                    worst = c1
            t_calls = time.perf_counter() - t0
            summary = RunSummary(end_ns=n)
            rec.finish(summary)
            t_all = time.perf_counter() - t0
            dropped = sum(summary.dropped.values())
            print(f"  {label:>12}, {name:>20}: producer {t_calls / n * 1e6:4.2f} µs per call, "
                  f"worst pair {worst / 1e6:6.2f} ms; {n / t_all / 1e3:5.0f}k msg/s to a "
                  f"finished file ({t_all:.2f} s), {dropped} dropped")  # fmt: skip
    sys.setswitchinterval(old)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--burners", type=int, default=2)
    ap.add_argument("--messages", type=int, default=300_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        print(f"1. lateness of the boat in real time, {args.seconds:g} s each "
              "(ms after the due time)")  # fmt: skip
        for nb in (0, args.burners):
            lateness(args.seconds, nb, tmp)
        print(f"2. recorder throughput, {args.messages:,} votes and outputs")
        for nb in (0, args.burners):
            throughput(args.messages, nb, tmp)


if __name__ == "__main__":
    main()
