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

3. ``--rounds R [--baseline DIR]`` (issue 17): cold ``load()``s in fresh processes, this tree
   and (with ``--baseline``, a checkout of another commit, e.g. ``git archive main | tar -x
   -C DIR``) the baseline alternately, R rounds: the medians of the load time, messages/s and
   peak memory (RSS above the imports, against the bytes of the frames returned, target <=
   3x), and the ratio to one ``iter_decoded_messages`` pass over the same file in the same
   run (target >= 40x), and each figure's ratio to the baseline's; the same again in fresh
   processes where numba's start-up (about 0.17 s, once per process: ``bbs replay`` and
   ``bbs report`` need it for their replay kernels anyway) was done before the timer.
4. ``--commands LOG [--baseline DIR]``: the peak RSS of ``load()``, ``bbs replay`` and ``bbs
   report`` on LOG (a boat log, e.g. ``bbs record --duration 600``), each a fresh process,
   median of ``--rounds``; targets: replay and report <= 1.5x load()'s peak.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import statistics
import subprocess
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
    t0 = time.perf_counter()
    log = load(path)
    t_load = time.perf_counter() - t0
    n = log.votes.height + log.outputs.height
    return t_load, time_mcap(path, n), n


def time_mcap(path: Path, n: int | None = None) -> float:
    """One pass of mcap's ``iter_decoded_messages`` over the votes and outputs of ``path``."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    t0 = time.perf_counter()
    count = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, msg in reader.iter_decoded_messages():
            if channel.topic.startswith(("/bbs/votes/", "/bbs/effectors/")):
                count += 1
                _ = msg.value
    t_mcap = time.perf_counter() - t0
    assert n is None or count == n, (count, n)
    return t_mcap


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


def _tree() -> str:
    import recorders

    return str(Path(recorders.__file__).resolve().parent.parent)


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def _peak_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3  # KB on Linux


def cold_load(path: Path, numba_ready: bool = False) -> dict[str, Any]:
    """One cold ``load()`` in this (fresh) process: its time, rows, the frames' bytes and
    the peak RSS above the imports. ``numba_ready``: after numba's start-up in the process
    (as in ``bbs replay`` and ``bbs report``, whose replay kernels start it anyway)."""
    import numpy  # noqa: F401
    import polars  # noqa: F401

    if numba_ready:
        from recorders import wirekernel

        wirekernel.warm_up()
        for t in wirekernel._warm:
            t.join()  # type: ignore[attr-defined]
    before = _rss_mb()
    c0 = time.process_time()
    t0 = time.perf_counter()
    log = load(path)
    dt = time.perf_counter() - t0
    cpu = time.process_time() - c0
    frames = log.votes.estimated_size() + log.outputs.estimated_size()
    return {"tree": _tree(), "s": dt, "cpu_s": cpu,
            "n": log.votes.height + log.outputs.height, "frames_mb": frames / 1e6,
            "peak_mb": _peak_mb() - before, "total_peak_mb": _peak_mb()}  # fmt: skip


def _child(root: Path, args: list[str]) -> dict[str, Any]:
    here = Path(__file__).resolve()
    cmd = [sys.executable, str(here), *args]
    out = subprocess.run(cmd, cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                         capture_output=True, text=True, check=True)  # fmt: skip
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def _sides(baseline: Path | None) -> dict[str, Path]:
    here = Path(__file__).resolve().parent.parent
    return {"this tree": here} if baseline is None else {
        "baseline": baseline.resolve(), "this tree": here}  # fmt: skip


def rounds(path: Path, n_rounds: int, baseline: Path | None) -> None:
    sides = _sides(baseline)
    ready = {f"{name}, numba started": root for name, root in sides.items()}
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in [*sides, *ready]}
    for _ in range(n_rounds):
        for name, root in sides.items():
            runs[name].append(_child(root, ["--cold-load", str(path)]))
            runs[f"{name}, numba started"].append(
                _child(root, ["--cold-load", str(path), "--ready"]))
    sides = {**sides, **ready}
    t_mcap = time_mcap(path)
    med: dict[str, dict[str, float]] = {}
    for name, rs in runs.items():
        m = med[name] = {k: statistics.median(r[k] for r in rs) for k in ("s", "cpu_s", "peak_mb")}
        m["frames_mb"] = rs[0]["frames_mb"]
        n = rs[0]["n"]
        m["rate"] = n / m["s"]
        m["vs_mcap"] = t_mcap / m["s"]
        m["mem"] = m["peak_mb"] / m["frames_mb"]
        times = ", ".join(f"{r['s']:.3f}" for r in rs)
        peaks = ", ".join(f"{r['peak_mb']:.0f}" for r in rs)
        print(f"{name} ({sides[name]}), medians of {n_rounds} load()s, each in a fresh process:")
        print(f"  load(): {m['s']:.3f} s ({times}): {m['rate'] / 1e6:.2f}M msg/s (target >= 4M), "
              f"{m['vs_mcap']:.1f}x iter_decoded_messages (target >= 40x)")  # fmt: skip
        cpus = ", ".join(f"{r['cpu_s']:.3f}" for r in rs)
        print(f"  CPU time of load(), all threads: {m['cpu_s']:.3f} s ({cpus})")
        print(f"  peak RSS above the imports: {m['peak_mb']:.0f} MB ({peaks}) for "
              f"{m['frames_mb']:.0f} MB of frames: {m['mem']:.2f}x (target <= 3x)")  # fmt: skip
    print(f"mcap iter_decoded_messages, same file, same run: {t_mcap:.2f} s "
          f"({runs['this tree'][0]['n'] / t_mcap / 1e3:.0f}k msg/s)")  # fmt: skip
    if baseline is not None:
        for what in ("", ", numba started"):
            b, h = med["baseline" + what], med["this tree" + what]
            print(f"ratio to the baseline{what}: load() {b['s'] / h['s']:.2f}x faster (CPU "
                  f"{b['cpu_s'] / h['cpu_s']:.2f}x less), peak memory "
                  f"{h['peak_mb'] / b['peak_mb']:.2f}x")  # fmt: skip


def command_peak(kind: str, log: str) -> dict[str, Any]:
    """The peak RSS of one command in this (fresh) process: ``load`` or a ``bbs`` command."""
    if kind == "load":
        load(log)
    else:
        from bbs_replay.cli import main as cli

        with contextlib.suppress(SystemExit):
            cli([kind, log], standalone_mode=False)
    return {"tree": _tree(), "total_peak_mb": _peak_mb()}


def commands(log: Path, n_rounds: int, baseline: Path | None) -> None:
    sides = _sides(baseline)
    size = log.stat().st_size / 1e6
    print(f"{log}: {size:.1f} MB; peak RSS of the whole process, medians of {n_rounds}")
    for name, root in sides.items():
        peaks: dict[str, list[float]] = {"load": [], "replay": [], "report": []}
        for _ in range(n_rounds):
            for kind in peaks:
                r = _child(root, ["--command-peak", kind, str(log)])
                peaks[kind].append(r["total_peak_mb"])
        med = {k: statistics.median(v) for k, v in peaks.items()}
        print(f"{name} ({root}):")
        for kind, v in peaks.items():
            ratio = med[kind] / med["load"]
            extra = "" if kind == "load" else f", {ratio:.2f}x load()'s (target <= 1.5x)"
            print(f"  {kind:>6}: {med[kind]:.0f} MB ({', '.join(f'{x:.0f}' for x in v)}){extra}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=1_200_000)
    ap.add_argument("--log", type=Path, default=None, help="reuse/keep the big log here")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--rounds", type=int, default=0, help="cold load()s in fresh processes")
    ap.add_argument("--baseline", type=Path, default=None, help="another checkout to compare")
    ap.add_argument("--commands", type=Path, default=None, help="peak RSS of load, replay, "
                    "report on this log")  # fmt: skip
    ap.add_argument("--cold-load", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--ready", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--command-peak", nargs=2, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.cold_load is not None:
        print(json.dumps(cold_load(args.cold_load, args.ready)))
        return
    if args.command_peak is not None:
        print(json.dumps(command_peak(*args.command_peak)))
        return
    if args.commands is not None:
        commands(args.commands, max(1, args.rounds), args.baseline)
        return
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        path = args.log or tmp / "big.mcap"
        if not path.exists():
            t0 = time.perf_counter()
            n = write_big_log(path, args.messages)
            dt = time.perf_counter() - t0
            print(f"wrote {n:,} messages to {path} ({path.stat().st_size / 1e6:.1f} MB) "
                  f"in {dt:.2f} s: {n / dt / 1e3:.0f}k msg/s through McapRecorder")  # fmt: skip
        if args.rounds:
            rounds(path, args.rounds, args.baseline)
            return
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
