"""Benchmark: how much faster than real time the boat simulation runs, and what recording costs.

    python benchmarks/bench_sim.py [--scenario default] [--seeds 5] [--policy weighted]
                                   [--rounds 3] [--baseline DIR]

Runs the scenario for each seed with no sink (the pure simulation and runtime cost), with a
MemorySink (every reading, vote, output and snapshot kept) and with an ``McapRecorder``
(zstd, the world's geometry, as ``bbs record`` writes it), the three alternated run by run so
that load from other jobs on the machine hits them alike, and prints for each the simulated
time, the wall time and their ratio, and the share of the recorded runs' wall time spent
recording (issue 17: >= 1000x real time without recording, recording <= 20%).

``--baseline DIR`` (a checkout of another commit, e.g. ``git archive main | tar -x -C DIR``)
runs this script there and here alternately, ``--rounds`` times each, in fresh processes, and
prints each side's medians and the ratio: the before/after in one run. Each figure is also
given by the process's CPU time (steadier than the wall clock when other jobs share the
machine; the targets are the wall clock's). ``--memory`` prints
the recorder's peak memory for runs of 1, 16 and 64 simulated minutes instead. ``--floor``
prints, by CPU time, what a recorded run's share would be for sinks that do less than a
recorder can: a sink that does nothing, and one that only packs each call's raw values into a
buffer (``struct``, the recorder's own reading encoders, the snapshot's floats) and compresses
it every simulated second, with no MCAP framing, no index and no world messages.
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
from pathlib import Path
from typing import Any


def measure(scenario: str, seeds: int, policy: str) -> dict[str, Any]:
    import recorders
    from bbs_replay import MemorySink
    from bbs_replay.sim import build, load_scenario, simulate
    from recorders.recorder import McapRecorder

    try:  # (a baseline tree from before the writer process has none)
        from recorders import process
    except ImportError:
        ProcessRecorder = None  # noqa: N806
    else:  # (an editable install may find this tree's module for a baseline tree)
        same_tree = Path(process.__file__).parent == Path(recorders.__file__).parent
        ProcessRecorder = process.ProcessRecorder if same_tree else None  # noqa: N806

    sc = load_scenario(scenario)
    geometry = build(sc).world.geometry()
    labels = ["no sink", "MemorySink", "McapRecorder"]
    if ProcessRecorder is not None:
        labels.append("ProcessRecorder")
    walls = dict.fromkeys(labels, 0.0)
    cpus = dict.fromkeys(walls, 0.0)  # this process's CPU time: steadier on a shared machine
    writer_cpu = writer_startup = 0.0  # the writer processes' (ProcessRecorder)
    sim_ns = events = 0
    with tempfile.TemporaryDirectory() as d:
        simulate(sc, seed=0, policy=policy)  # warm up (imports, caches)
        for seed in range(seeds):
            for label in walls:
                if label == "no sink":
                    sinks: list[Any] = []
                elif label == "MemorySink":
                    sinks = [MemorySink()]
                elif label == "McapRecorder":
                    sinks = [McapRecorder(Path(d) / f"{seed}.mcap", geometry=geometry)]
                else:
                    # as ``bbs record`` makes it: before the simulation is built, so that the
                    # writer has started (0.2 s of imports, on the other core) by the run
                    assert ProcessRecorder is not None
                    sinks = [ProcessRecorder(Path(d) / f"p{seed}.mcap", geometry=geometry)]
                    sinks[0].ready(timeout=30)
                t0, c0 = time.perf_counter(), time.process_time()
                s = simulate(sc, seed=seed, policy=policy, sinks=sinks)
                walls[label] += time.perf_counter() - t0
                cpus[label] += time.process_time() - c0
                if label == "ProcessRecorder":
                    writer_cpu += sinks[0].writer_cpu_s - sinks[0].writer_startup_cpu_s
                    writer_startup += sinks[0].writer_startup_cpu_s
            sim_ns += s.end_ns
            events += s.readings + s.votes + s.outputs
    sim_s = sim_ns / 1e9
    import bbs_replay

    out = {
        "tree": str(Path(bbs_replay.__file__).parent.parent),
        "sim_s": sim_s,
        "seeds": seeds,
        "events": events,
        "wall": walls,
        "x": {k: sim_s / v for k, v in walls.items()},
        "share": (walls["McapRecorder"] - walls["no sink"]) / walls["McapRecorder"],
        "cpu_x": {k: sim_s / v for k, v in cpus.items()},
        "cpu_share": (cpus["McapRecorder"] - cpus["no sink"]) / cpus["McapRecorder"],
    }
    if ProcessRecorder is not None:
        w, c, bare = walls["ProcessRecorder"], cpus["ProcessRecorder"], cpus["no sink"]
        out["process"] = {
            "share": (w - walls["no sink"]) / w,  # what bbs record's user waits for
            "cpu_share": (c - bare) / c,  # the simulation's process alone
            # all the CPU recording costs (this process's extra and the writer's, its
            # start-up apart) against all the CPU of the recorded run
            "total_cpu_share": (c - bare + writer_cpu) / (c + writer_cpu),
            "writer_cpu_ms": writer_cpu / seeds * 1000,
            "writer_startup_cpu_ms": writer_startup / seeds * 1000,
            "inline_cpu_ms": (cpus["McapRecorder"] - bare) / seeds * 1000,
            "process_cpu_ms": (c - bare + writer_cpu) / seeds * 1000,
        }
    return out


def recording_memory(lengths_s: tuple[int, ...] = (60, 960, 3840)) -> None:
    """The recorder's peak memory (tracemalloc, above the run without it) for runs of the
    synthetic agent of several lengths (the boat's run ends when it docks): flat is the
    target (issue 17)."""
    import tracemalloc

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    import synthetic_agent as synthetic

    from bbs_replay import seconds
    from recorders.process import ProcessRecorder
    from recorders.recorder import McapRecorder

    with tempfile.TemporaryDirectory() as d:
        for secs in lengths_s:
            peaks = []
            writer = None
            for sinks in ([], [McapRecorder(Path(d) / "m.mcap")],
                          [ProcessRecorder(Path(d) / "p.mcap")]):  # fmt: skip
                tracemalloc.start()
                s = synthetic.agent(1).run(seconds(secs), seed=1, sinks=sinks)
                peaks.append(tracemalloc.get_traced_memory()[1])
                tracemalloc.stop()
                if sinks and isinstance(sinks[0], ProcessRecorder):
                    writer = sinks[0].writer_maxrss_kb / 1024
            n = s.readings + s.votes + s.outputs
            extra = (peaks[1] - peaks[0]) / 1e6
            side = (peaks[2] - peaks[0]) / 1e6
            print(f"recording {secs:5d} s of the synthetic agent ({n:,} records): peak "
                  f"{extra:.2f} MB above the run without a recorder; ProcessRecorder "
                  f"{side:.2f} MB on the simulation's side, the writer's peak RSS "
                  f"{writer:.1f} MB")  # fmt: skip


def floor(scenario: str, seeds: int, policy: str, rounds: int) -> None:
    """The share of a recorded run's CPU time taken by sinks that do less than a recorder
    (see the module's docstring): how low any recorder called once per record can go."""
    import struct
    import zlib

    import zstandard

    from bbs_replay import BaseSink
    from bbs_replay.runlog import SensorSpec, parse_components
    from bbs_replay.sim import build, load_scenario, simulate
    from recorders.recorder import McapRecorder, _reading_encoder

    vote_pack = struct.Struct("<ddqqqq").pack
    output_pack = struct.Struct("<dBIBq").pack
    boat_pack, mover_pack = struct.Struct("<5d").pack, struct.Struct("<3d").pack
    compress = zstandard.ZstdCompressor(level=1).compress

    class Pack(BaseSink):
        def start(self, run: Any) -> None:
            self.buf, self.t0 = bytearray(), 0
            specs = parse_components(run.agent, "agent")
            self.enc = {
                c.name: _reading_encoder(dict(c.fields)) for c in specs if isinstance(c, SensorSpec)
            }

        def _tick(self, t: int) -> None:
            if t - self.t0 >= 1_000_000_000:
                data = bytes(self.buf)
                compress(data)
                zlib.crc32(data)
                self.buf, self.t0 = bytearray(), t

        def vote(self, v: Any) -> None:
            self.buf += vote_pack(v.value, v.priority, v.lifetime_ns, v.cast_ns, v.arrival_ns,
                                  v.seq)  # fmt: skip
            self._tick(v.arrival_ns)

        def output(self, o: Any) -> None:
            self.buf += output_pack(o.value, o.mode, o.n_live, o.clamped, o.t_ns)
            self._tick(o.t_ns)

        def reading(self, r: Any) -> None:
            self.buf += self.enc[r.sensor](r.data) or b""
            self._tick(r.t_ns)

        def world(self, t: int, snap: Any) -> None:
            b = snap["boat"]
            self.buf += boat_pack(b["x"], b["y"], b["heading"], b["speed"], b["yaw_rate"])
            for m in snap["movers"]:
                self.buf += mover_pack(m["x"], m["y"], m["radius"])

    sc = load_scenario(scenario)
    geometry = build(sc).world.geometry()
    labels = ("no sink", "BaseSink", "packing sink", "McapRecorder")
    cpu = dict.fromkeys(labels, 0.0)
    with tempfile.TemporaryDirectory() as d:
        simulate(sc, seed=0, policy=policy)
        for _ in range(rounds):
            for seed in range(seeds):
                for label in labels:
                    sinks: list[Any] = {
                        "no sink": [], "BaseSink": [BaseSink()], "packing sink": [Pack()],
                        "McapRecorder": [McapRecorder(Path(d) / "f.mcap", geometry=geometry)],
                    }[label]  # fmt: skip
                    c0 = time.process_time()
                    simulate(sc, seed=seed, policy=policy, sinks=sinks)
                    cpu[label] += time.process_time() - c0
    n = rounds * seeds
    for label in labels:
        extra = (cpu[label] - cpu["no sink"]) / n
        print(f"{label:>13}: {cpu[label] / n * 1000:6.1f} ms of CPU a run, {extra * 1000:+6.1f} ms "
              f"over no sink: share {extra / (cpu[label] / n):.1%}")  # fmt: skip


def show(r: dict[str, Any], prefix: str = "") -> None:
    for label, wall in r["wall"].items():
        print(
            f"{prefix}{label:>12}: {r['sim_s']:7.1f} s simulated in {wall:5.2f} s wall "
            f"({wall / r['seeds']:.3f} s per run): {r['x'][label]:6.0f}x real time, "
            f"{r['events'] / wall:,.0f} readings+votes+outputs/s"
        )
    print(f"{prefix}recording share of a recorded run, McapRecorder: {r['share']:.1%}")
    cx = ", ".join(f"{k} {v:.0f}x" for k, v in r["cpu_x"].items())
    print(f"{prefix}by CPU time: {cx}; recording share {r['cpu_share']:.1%}")
    if "process" in r:
        show_process(r["process"], prefix)


def show_process(p: dict[str, float], prefix: str = "") -> None:
    print(f"{prefix}ProcessRecorder (bbs record): recording share of the wall time "
          f"{p['share']:.1%} (target <= 20%); of this process's CPU {p['cpu_share']:.1%}; of "
          f"all the CPU {p['total_cpu_share']:.1%} (recording {p['process_cpu_ms']:.0f} ms of "
          f"CPU a run, in-process {p['inline_cpu_ms']:.0f} ms; the writer's start-up "
          f"{p['writer_startup_cpu_ms']:.0f} ms more, once per recording)")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--policy", default="weighted")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--baseline", type=Path, default=None, help="another checkout to compare")
    ap.add_argument("--memory", action="store_true", help="the recorder's memory by run length")
    ap.add_argument("--floor", action="store_true", help="shares of sinks doing less (CPU)")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory:
        recording_memory()
        return
    if args.floor:
        floor(args.scenario, args.seeds, args.policy, args.rounds)
        return
    if args.json:
        print(json.dumps(measure(args.scenario, args.seeds, args.policy)))
        return
    print(f"scenario {args.scenario!r}, policy {args.policy!r}, seeds 0..{args.seeds - 1}")
    if args.baseline is None:
        show(measure(args.scenario, args.seeds, args.policy))
        return
    here = Path(__file__).resolve().parent.parent
    sides = {"baseline": args.baseline.resolve(), "this tree": here}
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in sides}
    cmd = [sys.executable, str(here / "benchmarks" / "bench_sim.py"), "--json", "--scenario",
           args.scenario, "--seeds", str(args.seeds), "--policy", args.policy]  # fmt: skip
    for _ in range(args.rounds):
        for name, root in sides.items():
            out = subprocess.run(cmd, cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                                 capture_output=True, text=True, check=True)  # fmt: skip
            r = json.loads(out.stdout)
            assert Path(r["tree"]).resolve() == root, (r["tree"], root)
            runs[name].append(r)
    med: dict[str, dict[str, float]] = {}
    for name, rs in runs.items():
        med[name] = {k: statistics.median(r["x"][k] for r in rs) for k in rs[0]["x"]}
        med[name]["share"] = statistics.median(r["share"] for r in rs)
        print(f"{name} ({sides[name]}), medians of {args.rounds} rounds:")
        for k in rs[0]["x"]:
            xs = ", ".join(f"{r['x'][k]:.0f}" for r in rs)
            print(f"  {k:>12}: {med[name][k]:6.0f}x real time ({xs})")
        shares = ", ".join(f"{r['share']:.1%}" for r in rs)
        print(f"  recording share: {med[name]['share']:.1%} ({shares})")
        if all("process" in r for r in rs):
            p = {k: statistics.median(r["process"][k] for r in rs) for k in rs[0]["process"]}
            show_process(p, "  medians: ")
            ps = ", ".join(f"{r['process']['share']:.1%}" for r in rs)
            pc = ", ".join(f"{r['process']['total_cpu_share']:.1%}" for r in rs)
            print(f"  ProcessRecorder wall shares ({ps}); of all the CPU ({pc})")
        if all("cpu_x" in r for r in rs):  # (a baseline from before this figure has none)
            med[name]["cpu no sink"] = statistics.median(r["cpu_x"]["no sink"] for r in rs)
            cx = ", ".join(f"{r['cpu_x']['no sink']:.0f}" for r in rs)
            cs = ", ".join(f"{r['cpu_share']:.1%}" for r in rs)
            cshare = statistics.median(r["cpu_share"] for r in rs)
            print(f"  by CPU time: no sink {med[name]['cpu no sink']:.0f}x ({cx}); "
                  f"recording share {cshare:.1%} ({cs})")  # fmt: skip
    for k in runs["baseline"][0]["x"]:
        if k not in med["this tree"]:
            continue
        print(f"ratio {k}: {med['this tree'][k] / med['baseline'][k]:.2f}x the baseline")
    if all("cpu no sink" in m for m in med.values()):
        r = med["this tree"]["cpu no sink"] / med["baseline"]["cpu no sink"]
        print(f"ratio no sink by CPU time: {r:.2f}x the baseline")


if __name__ == "__main__":
    main()
