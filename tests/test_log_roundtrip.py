"""The MCAP log round trip: what the in-memory sink saw comes back identical from the file."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import polars as pl
import pytest
import synthetic_agent as synthetic

from bbs_replay import MemorySink, RunSummary, seconds
from bbs_replay.runlog import from_memory
from recorders.reader import load
from recorders.recorder import McapRecorder
from recorders.schemas import bbs_file, proto_text

ROOT = Path(__file__).resolve().parents[1]


def record(path: Path, seed: int, duration_s: float = 20.0, **kw: Any) -> MemorySink:
    mem = MemorySink()
    rec = McapRecorder(path, **kw)
    synthetic.agent(seed).run(seconds(duration_s), seed=seed, sinks=[mem, rec])
    return mem


def assert_same(path: Path, mem: MemorySink, *, bulk: bool = True) -> None:
    stats: dict[str, int] = {}
    got, want = load(path, bulk=bulk, stats=stats), from_memory(mem)
    assert stats["generic_rows"] == (0 if bulk else got.votes.height + got.outputs.height)
    assert got.votes.height > 1000
    assert got.votes.equals(want.votes)
    assert got.outputs.equals(want.outputs)
    assert got.events.equals(want.events)
    assert got.config == want.config
    assert set(got.readings) == set(want.readings)
    for name, df in want.readings.items():
        assert got.readings[name].equals(df.cast(got.readings[name].schema)), name  # type: ignore[arg-type]
    assert not got.recovered and got.recovery_note == ""


@pytest.mark.parametrize(
    ("seed", "compression", "chunk_size"),
    [(1, "zstd", 1 << 20), (2, "lz4", 4096), (3, "none", 20_000), (4, "zstd", 1024)],
    ids=["zstd-1MiB", "lz4-4KiB", "none-20KB", "zstd-1KiB"],
)
def test_every_vote_output_event_and_reading_comes_back(
    tmp_path: Path, seed: int, compression: str, chunk_size: int
) -> None:
    path = tmp_path / "run.mcap"
    mem = record(path, seed, compression=compression, chunk_size=chunk_size)
    assert_same(path, mem)


def test_bulk_path_and_generic_decoder_agree(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    mem = record(path, 5, duration_s=10, chunk_size=8192)
    assert_same(path, mem, bulk=False)
    a, b = load(path), load(path, bulk=False)
    assert a.votes.equals(b.votes) and a.outputs.equals(b.outputs)


def test_every_mode_and_winner_is_exercised(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record(path, 6, duration_s=20)
    log = load(path)
    assert set(log.outputs["mode"].unique()) == {"FUSED", "OVERRIDE", "FALLBACK", "IDLE"}
    winners = set(log.outputs.filter(pl.col("mode") == "OVERRIDE")["winner"].unique())
    assert winners == {"avoid"}
    assert log.outputs.filter(pl.col("mode") != "OVERRIDE")["winner"].null_count() > 0
    kinds = set(log.events["kind"])
    assert {"started", "finished", "fault", "restarted", "refused_vote"} <= kinds


def test_file_decodes_with_mcap_and_mcap_protobuf_alone(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    mem = record(path, 7, duration_s=5)
    script = """
import json, sys
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
counts, first = {}, {}
with open(sys.argv[1], "rb") as f:
    r = make_reader(f, decoder_factories=[DecoderFactory()])
    meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
    for schema, channel, message, msg in r.iter_decoded_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == "/bbs/votes/speed/track" and "v" not in first:
            first["v"] = [msg.value, msg.priority, msg.lifetime_ns, msg.seq, msg.behavior,
                          msg.effector, msg.cast_ns, msg.arrival_ns, message.log_time,
                          message.publish_time]
        if channel.topic == "/bbs/effectors/speed" and msg.mode == 2 and "o" not in first:
            first["o"] = [msg.value, msg.winner, msg.n_live, msg.clamped, msg.t_ns]
assert not any(m.startswith(("bbs_replay", "recorders")) for m in sys.modules), "imported project"
print(json.dumps({"counts": counts, "first": first, "policy": meta["bbs.run"]["policy"]}))
"""
    out = subprocess.run(
        [sys.executable, "-c", script, str(path)], capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout)
    assert got["policy"] == "weighted"
    n_votes = sum(v for k, v in got["counts"].items() if k.startswith("/bbs/votes/"))
    n_outputs = sum(v for k, v in got["counts"].items() if k.startswith("/bbs/effectors/"))
    assert n_votes == len(mem.votes) and n_outputs == len(mem.outputs)
    assert got["counts"]["/bbs/events"] == len(mem.events)
    assert got["counts"]["/bbs/sensors/sonar"] == sum(r.sensor == "sonar" for r in mem.readings)
    v = next(x for x in mem.votes if x.effector == "speed" and x.behavior == "track")
    assert got["first"]["v"] == [v.value, v.priority, v.lifetime_ns, v.seq, "track", "speed",
                                 v.cast_ns, v.arrival_ns, v.arrival_ns, v.cast_ns]  # fmt: skip
    o = next(x for x in mem.outputs if x.effector == "speed" and x.mode.name == "OVERRIDE")
    assert got["first"]["o"] == [o.value, o.winner, o.n_live, o.clamped, o.t_ns]


@pytest.mark.skipif(
    shutil.which("rerun") is None and not Path(sys.executable).with_name("rerun").exists(),
    reason="no rerun CLI",
)
def test_rerun_checks_and_converts_the_file(tmp_path: Path) -> None:
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    path = tmp_path / "run.mcap"
    record(path, 8, duration_s=5, geometry=GEOMETRY)
    check = subprocess.run([rerun, "mcap", "check", str(path)], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr
    assert "/bbs/votes/speed/track" in check.stdout
    assert "error" not in check.stdout.lower()
    rrd = tmp_path / "out.rrd"
    conv = subprocess.run(
        [rerun, "mcap", "convert", str(path), "-d", "protobuf", "-o", str(rrd)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert conv.returncode == 0, conv.stderr
    assert rrd.stat().st_size > 10_000


GEOMETRY: dict[str, Any] = {
    "canal": {"length": 100.0, "width": 20.0},
    "banks": [[[0.0, -10.0], [100.0, -10.0]], [[0.0, 10.0], [100.0, 10.0]]],
    "buoys": [{"x": 20.0, "y": 2.0, "color": "red", "radius": 0.5},
              {"x": 40.0, "y": -2.0, "color": "green", "radius": 0.5}],
    "obstacles": [{"name": "rock", "x": 30.0, "y": 0.0, "radius": 1.5, "moving": False},
                  {"name": "ferry", "x": 60.0, "y": 5.0, "radius": 3.0, "moving": True}],
    "dock": {"x": 95.0, "y": 0.0, "radius": 2.0},
}  # fmt: skip


def test_world_geometry_snapshots_and_mission_come_back(tmp_path: Path) -> None:
    from bbs_replay import Agent, Effector
    from bbs_replay.sinks import RunInfo

    path = tmp_path / "world.mcap"
    mem = MemorySink()
    rec = McapRecorder(path, geometry=GEOMETRY)
    info = RunInfo("0.1.0", "weighted", 100.0, True, 3, seconds(1),
                   Agent().add(Effector("speed", 10**8)).describe())  # fmt: skip
    for s in (mem, rec):
        s.start(info)
    for i in range(10):
        t = i * 100_000_000
        snap = {
            "boat": {"x": 0.5 * i, "y": 0.1, "heading": 0.2 * i, "speed": 1.0, "yaw_rate": -0.1},
            "movers": [{"name": "ferry", "x": 60.0 - i, "y": 5.0, "radius": 3.0}],
            "buoys_passed": i // 4,
        }
        for s in (mem, rec):
            s.world(t, snap)
    summary = RunSummary(end_ns=seconds(1), mission={"buoys_passed": 2, "buoys_total": 2,
                                                     "collisions": 0, "docked": True})  # fmt: skip
    for s in (mem, rec):
        s.finish(summary)
    got, want = load(path), from_memory(mem, GEOMETRY)
    assert got.geometry == want.geometry == GEOMETRY
    assert want.boat is not None and got.boat is not None and got.boat.equals(want.boat)
    assert want.movers is not None and got.movers is not None
    assert got.movers.equals(want.movers)
    assert got.mission == want.mission == summary.mission


def test_committed_proto_text_matches_runtime_descriptors() -> None:
    committed = (ROOT / "recorders" / "proto" / "bbs" / "v1" / "bbs.proto").read_text()
    assert committed == proto_text(bbs_file())
    fd = bbs_file()
    vote = next(m for m in fd.message_type if m.name == "Vote")
    assert [(f.name, f.number) for f in vote.field] == [
        ("value", 1), ("priority", 2), ("lifetime_ns", 3), ("seq", 4), ("behavior", 5),
        ("effector", 6), ("cast_ns", 7), ("arrival_ns", 8),
    ]  # fmt: skip
    for line in committed.splitlines():
        if line.strip().startswith(("double", "sfixed64", "string", "fixed32", "bool", "Mode")):
            name, num = line.split()[1], int(line.split("=")[1].strip(" ;"))
            assert any(f.name == name and f.number == num for m in fd.message_type for f in m.field)


def test_recorder_finishes_the_file_when_the_run_raises(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    agent = synthetic.agent(9)
    boom = {"n": 0}
    original = agent.effectors["speed"].apply

    def apply(out: Any) -> None:
        boom["n"] += 1
        if boom["n"] == 300:  # a real Ctrl-C (a KeyboardInterrupt raised by code is a fault)
            os.kill(os.getpid(), signal.SIGINT)
        original(out)

    agent.effectors["speed"].apply = apply  # type: ignore[method-assign]
    mem = MemorySink()
    with pytest.raises(KeyboardInterrupt):
        agent.run(seconds(60), seed=9, sinks=[mem, McapRecorder(path)])
    log = load(path)
    assert not log.recovered
    assert log.votes.equals(from_memory(mem).votes)
    assert math.isclose(log.outputs.height, len(mem.outputs))


def test_short_default_scenario_run_round_trips(tmp_path: Path) -> None:
    sim = pytest.importorskip("bbs_replay.sim")
    scenario = sim.load_scenario("default")
    geometry = sim.build(scenario).world.geometry()
    path = tmp_path / "sim.mcap"
    mem = MemorySink()
    rec = McapRecorder(path, geometry=geometry)
    summary = sim.simulate(scenario, duration_ns=seconds(30), sinks=[mem, rec])
    got, want = load(path), from_memory(mem, geometry)
    assert got.votes.height > 100 and got.votes.equals(want.votes)
    assert got.outputs.equals(want.outputs)
    assert got.events.equals(want.events)
    for name, df in want.readings.items():
        assert got.readings[name].equals(df.cast(got.readings[name].schema)), name  # type: ignore[arg-type]
    assert got.boat is not None and want.boat is not None and got.boat.equals(want.boat)
    assert (got.movers is None) == (want.movers is None)
    if want.movers is not None and got.movers is not None:
        assert got.movers.equals(want.movers)
    assert got.geometry == geometry
    assert got.mission == summary.mission
    assert got.config.scenario == scenario.text


def test_hand_encoded_world_messages_equal_protobuf_built_ones(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from bbs_replay.sinks import RunInfo
    from recorders.schemas import POSE_IN_FRAME, SchemaSet

    path = tmp_path / "w.mcap"
    rec = McapRecorder(path)
    rec.start(RunInfo("0", "weighted", 100.0, True, 0, seconds(1), {"components": []}))
    snaps = []
    for i in range(5):
        t = 123_456_789 * i
        snap = {
            "boat": {"x": 1.5 * i, "y": -2.0, "heading": 0.3 * i - 0.6, "speed": 0.5,
                     "yaw_rate": 0.01},
            "movers": [{"name": "ferry", "x": 10.0 - i, "y": 3.0, "radius": 2.5},
                       {"name": "barge", "x": 4.0, "y": 1.0 * i, "radius": 1.0}],
            "buoys_passed": i,
        }  # fmt: skip
        snaps.append((t, snap))
        rec.world(t, snap)
    rec.finish(RunSummary())
    schemas = SchemaSet()
    pose_cls = schemas.message_class(POSE_IN_FRAME)
    with open(path, "rb") as f:
        got = [
            (c.topic, m.log_time, d)
            for _s, c, m, d in make_reader(f, decoder_factories=[DecoderFactory()])
            .iter_decoded_messages(topics=["/world/boat", "/world/scene"])
        ]  # fmt: skip
    assert len(got) == 10
    for t, snap in snaps:
        b = snap["boat"]
        pose = next(d for topic, lt, d in got if topic == "/world/boat" and lt == t)
        want = pose_cls(
            timestamp={"seconds": t // 10**9, "nanos": t % 10**9}, frame_id="world",
            pose={"position": {"x": b["x"], "y": b["y"]},
                  "orientation": {"z": math.sin(b["heading"] / 2),
                                  "w": math.cos(b["heading"] / 2)}},
        )  # fmt: skip
        assert pose.SerializeToString(deterministic=True) == want.SerializeToString(
            deterministic=True
        )
        scene = next(d for topic, lt, d in got if topic == "/world/scene" and lt == t)
        assert [e.id for e in scene.entities] == ["obstacle/ferry", "obstacle/barge"]
        for e, m in zip(scene.entities, snap["movers"], strict=True):
            cyl = e.cylinders[0]
            assert (cyl.pose.position.x, cyl.pose.position.y) == (m["x"], m["y"])
            assert cyl.size.x == cyl.size.y == 2 * m["radius"]
            assert e.frame_id == "world" and e.timestamp.nanos == t % 10**9
