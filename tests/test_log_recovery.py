"""A log whose writer died: its complete chunks are recovered, and it says so."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest
import synthetic_agent as synthetic
from click.testing import CliRunner
from mcap.records import Message
from mcap.stream_reader import StreamReader

from bbs_replay import MemorySink, seconds
from bbs_replay.cli import main
from bbs_replay.runlog import from_memory
from recorders.reader import load
from recorders.recorder import McapRecorder

RECORDER = """
import sys
sys.path.insert(0, sys.argv[2])  # tests/, for the test agent
from bbs_replay import seconds
import synthetic_agent as synthetic
from recorders.recorder import McapRecorder
rec = McapRecorder(sys.argv[1], chunk_size=32 * 1024, flush_interval_s=0.1)
synthetic.agent(3, fast=2).run(seconds(100_000), seed=3, sinks=[rec])
"""


def complete_chunk_counts(path: Path) -> dict[int, int]:
    """Messages per channel id in the complete chunks, read with mcap's own StreamReader."""
    counts: dict[int, int] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Message):
                    counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
        except Exception:  # the cut
            pass
    return counts


def test_a_killed_recording_is_recovered(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    tests_dir = str(Path(__file__).resolve().parent)
    proc = subprocess.Popen([sys.executable, "-c", RECORDER, str(path), tests_dir])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if path.exists() and path.stat().st_size > 400_000:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the recording did not grow")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL

    result = CliRunner().invoke(main, ["info", str(path)])
    assert result.exit_code == 0, result.output
    assert "RECOVERED" in result.output and "recovered" in result.output
    data = json.loads(CliRunner().invoke(main, ["info", str(path), "--format", "json"]).stdout)
    assert data["recovered"] and not data["whole"] and data["summary"] is None
    expected = complete_chunk_counts(path)
    assert data["messages"] == sum(expected.values()) > 1000
    assert data["recovery_note"].startswith(f"recovered {data['chunks']} of ? chunks, ")

    log = load(path)
    assert log.recovered and "of ? chunks" in log.recovery_note
    assert str(data["messages"]) in log.recovery_note
    n_vote_output = log.votes.height + log.outputs.height
    by_topic = {t["topic"]: t["messages"] for t in data["topics"]}
    assert n_vote_output == sum(
        n for t, n in by_topic.items() if t.startswith(("/bbs/votes/", "/bbs/effectors/"))
    )
    # what was recovered is exactly the start of the same (deterministic) run
    end = int(log.votes["arrival_ns"].max())  # type: ignore[arg-type]
    mem = MemorySink()
    synthetic.agent(3, fast=2).run(end + 1, seed=3, sinks=[mem])
    want = from_memory(mem).votes.head(log.votes.height)
    assert log.votes.equals(want)


@pytest.mark.parametrize("where", ["mid-chunk", "after-a-chunk"])
def test_a_truncated_copy_reads_its_complete_chunks(tmp_path: Path, where: str) -> None:
    whole = tmp_path / "whole.mcap"
    mem = MemorySink()
    synthetic.agent(4).run(seconds(30), seed=4, sinks=[mem, McapRecorder(whole, chunk_size=8192)])
    data = whole.read_bytes()
    from recorders.mcapscan import scan

    s = scan(whole)
    chunks = [(c.offset, c.length) for c in s.chunks]
    s.close()
    k = len(chunks) // 2
    off, length = chunks[k]
    cut = off + length // 2 if where == "mid-chunk" else off  # before chunk k's first byte
    cut_path = tmp_path / "cut.mcap"
    cut_path.write_bytes(data[:cut])
    log = load(cut_path)
    assert log.recovered
    assert log.recovery_note.startswith(f"recovered {k} of ? chunks")
    if where == "mid-chunk":
        assert f"ends mid-chunk at byte {off}" in log.recovery_note
    full = from_memory(mem)
    assert log.votes.equals(full.votes.head(log.votes.height))
    outs = full.outputs.head(log.outputs.height)
    assert log.outputs.equals(outs)
    assert log.outputs.height < full.outputs.height
    assert log.mission is None
    assert isinstance(log.events, pl.DataFrame)
    assert os.path.getsize(cut_path) == cut


def test_info_on_a_recovered_sim_log_still_reports_the_mission(tmp_path: Path) -> None:
    sim = pytest.importorskip("bbs_replay.sim")
    scenario = sim.load_scenario("default")
    setup = sim.build(scenario)
    whole = tmp_path / "sim.mcap"
    rec = McapRecorder(whole, chunk_size=16_384, geometry=setup.world.geometry())
    setup.agent.run(seconds(90), seed=setup.seed, sinks=[rec], world=setup.world,
                    physics_period_ns=setup.physics_period_ns, scenario=scenario.text)  # fmt: skip
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    result = CliRunner().invoke(main, ["info", str(cut), "--format", "json"])
    assert result.exit_code == 0
    info = json.loads(result.stdout)
    assert info["recovered"] and info["interrupted"] is None
    log = load(cut)
    assert log.boat is not None
    assert info["mission"]["buoys_passed"] == int(log.boat["buoys_passed"][-1])
    assert info["mission"]["buoys_total"] == len(setup.world.geometry()["buoys"])
    assert info["mission"]["docked"] is None


def test_a_damaged_file_is_one_clear_line_never_a_traceback(tmp_path: Path) -> None:
    """Random bytes flipped in a log: every command either reads it or says it is damaged."""
    import random

    from click.testing import CliRunner

    from bbs_replay.cli import main

    data = (
        Path(__file__).resolve().parents[1] / "fixtures" / "logs" / "synthetic.mcap"
    ).read_bytes()
    runner = CliRunner()
    for seed in range(12):
        rng = random.Random(seed)
        damaged = bytearray(data)
        for _ in range(rng.randint(1, 12)):
            damaged[rng.randrange(len(damaged))] = rng.randrange(256)
        path = tmp_path / f"damaged{seed}.mcap"
        path.write_bytes(bytes(damaged))
        for args in (["info"], ["replay"], ["report", "--no-shapley"]):
            res = runner.invoke(main, [args[0], str(path), *args[1:]])
            assert res.exception is None or isinstance(res.exception, SystemExit), (
                seed,
                args,
                repr(res.exception),
            )
            if res.exit_code != 0:
                assert len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_a_slow_real_time_robot_is_flushed_about_every_second(tmp_path: Path) -> None:
    """3 messages a second on the wall clock: chunks close about every second, not every 16
    messages, so a crash loses about a second at most."""
    from conftest import Fixed
    from mcap.reader import make_reader

    from bbs_replay import Agent, Ballot, Effector, hz, millis
    from recorders.recorder import McapRecorder

    path = tmp_path / "slow.mcap"
    agent = Agent().add(
        Fixed("b", hz(1), [Ballot("speed", 1.0, 1.0, millis(900))]), Effector("speed", hz(2))
    )
    with McapRecorder(path, flush_interval_s=1.0) as rec:
        agent.run(millis(2600), sinks=[rec], clock="wall")
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert len(summary.chunk_indexes) >= 2
