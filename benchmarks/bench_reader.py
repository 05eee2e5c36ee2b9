"""Reader speed and recording cost (issue 4; figures in docs/log-format.md).

1. Writes (or reuses) a log of >= 1M vote and output messages by driving ``McapRecorder``
   with synthetic votes and outputs, then times, in the same run and on the same file,
   ``recorders.reader.load()`` (votes + outputs frames) against ``mcap``'s own
   ``iter_decoded_messages`` with ``mcap_protobuf``'s decoder, and prints the ratio
   (target >= 10x).
2. Measures the share of wall time spent recording in a simulated run: the same run with and
   without an ``McapRecorder`` sink, best of a few repeats (target < 1/3). It uses the boat
   simulation (``bbs_replay.sim``) when it is there, and the synthetic agent in any case.

    python benchmarks/bench_reader.py [--messages N] [--log PATH] [--repeats K]
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bbs_replay import EffectorOutput, MemorySink, Mode, RunSummary, Vote, seconds
from bbs_replay.sinks import BaseSink, RunInfo
from recorders.reader import load
from recorders.recorder import McapRecorder

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
import synthetic_agent as synthetic


def write_big_log(path: Path, n_messages: int) -> int:
    """Votes from 6 behaviors on 2 effectors, and the effectors' ticks: about 5 votes per
    output, like a busy robot. Returns the number of messages written."""
    agent = synthetic.agent(0)
    info = RunInfo("bench", "weighted", 100.0, True, 0, seconds(3600), agent.describe())
    rec = McapRecorder(path)
    rec.start(info)
    rng = random.Random(0)
    behaviors = ["cruise", "wander", "avoid", "track", "flaky", "dock"]
    modes = [Mode.FUSED, Mode.FUSED, Mode.FUSED, Mode.OVERRIDE, Mode.FALLBACK, Mode.IDLE]
    seq, t, n = 0, 0, 0
    while n < n_messages:
        t += 10_000_000
        for eff in ("speed", "heading"):
            for _ in range(5):
                b = rng.choice(behaviors)
                rec.vote(Vote(b, eff, rng.uniform(-3, 3), rng.choice([0.0, 1.0, 50.0, 100.0]),
                              300_000_000, t - 2_000_000, t, seq))  # fmt: skip
                seq += 1
            mode = rng.choice(modes)
            winner = "avoid" if mode is Mode.OVERRIDE else None
            rec.output(EffectorOutput(eff, t, rng.uniform(-3, 3), mode, rng.randint(0, 6),
                                      winner, rng.random() < 0.1))  # fmt: skip
            n += 6
    rec.finish(RunSummary(end_ns=t, votes=seq, outputs=n - seq))
    return n


def time_reader(path: Path) -> tuple[float, float, int]:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    t0 = time.perf_counter()
    log = load(path)
    t_load = time.perf_counter() - t0
    n = log.votes.height + log.outputs.height
    t0 = time.perf_counter()
    count = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, msg in reader.iter_decoded_messages():
            if channel.topic.startswith(("/bbs/votes/", "/bbs/effectors/")):
                count += 1
                _ = msg.value
    t_mcap = time.perf_counter() - t0
    assert count == n, (count, n)
    return t_load, t_mcap, n


class _Null(BaseSink):
    pass


def _best_pair(bare: Any, recorded: Any, repeats: int) -> tuple[float, float]:
    """Best time of each, the two run alternately so that load from other jobs on the
    machine hits both alike."""
    b = r = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        bare()
        b = min(b, time.perf_counter() - t0)
        t0 = time.perf_counter()
        recorded()
        r = min(r, time.perf_counter() - t0)
    return b, r


def recording_share(repeats: int, tmp: Path) -> list[tuple[str, float, float, int]]:
    rows = []

    def synth(sinks: list[Any]) -> None:
        synthetic.agent(1).run(seconds(60), seed=1, sinks=sinks)

    mem = MemorySink()
    synth([mem])
    n_synth = len(mem.votes) + len(mem.outputs) + len(mem.readings) + len(mem.events)
    bare, rec = _best_pair(
        lambda: synth([_Null()]), lambda: synth([McapRecorder(tmp / "synth.mcap")]), repeats
    )
    rows.append(("synthetic agent, 60 s", bare, rec, n_synth))
    try:
        from bbs_replay.sim import build, load_scenario, simulate
    except ImportError:
        return rows
    scenario = load_scenario("default")
    geometry = build(scenario).world.geometry()
    mem = MemorySink()
    simulate(scenario, sinks=[mem])
    n_sim = len(mem.votes) + len(mem.outputs) + len(mem.readings) + len(mem.events)
    n_sim += 3 * len(mem.worlds)
    bare, rec = _best_pair(
        lambda: simulate(scenario, sinks=[_Null()]),
        lambda: simulate(scenario, sinks=[McapRecorder(tmp / "sim.mcap", geometry=geometry)]),
        repeats,
    )
    rows.append(("boat simulation, default scenario", bare, rec, n_sim))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=1_200_000)
    ap.add_argument("--log", type=Path, default=None, help="reuse/keep the big log here")
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        path = args.log or tmp / "big.mcap"
        if not path.exists():
            t0 = time.perf_counter()
            n = write_big_log(path, args.messages)
            dt = time.perf_counter() - t0
            print(f"wrote {n:,} messages to {path} ({path.stat().st_size / 1e6:.1f} MB) "
                  f"in {dt:.2f} s: {n / dt / 1e3:.0f}k msg/s through McapRecorder")  # fmt: skip
        t_load, t_mcap, n = time_reader(path)
        print(f"load() votes+outputs: {n:,} messages in {t_load:.3f} s "
              f"({n / t_load / 1e6:.2f}M msg/s)")  # fmt: skip
        print(f"mcap iter_decoded_messages: {t_mcap:.3f} s ({n / t_mcap / 1e3:.0f}k msg/s)")
        print(f"ratio: load() is {t_mcap / t_load:.1f}x faster (target >= 10x)")
        for name, bare, rec, n_events in recording_share(args.repeats, tmp):
            share = (rec - bare) / rec
            print(f"{name}: {bare:.3f} s without recorder, {rec:.3f} s with; "
                  f"recording is {share:.1%} of wall time ({n_events:,} events; "
                  f"target < 33%)")  # fmt: skip


if __name__ == "__main__":
    main()
