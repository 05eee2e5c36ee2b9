"""``bbs info`` and ``bbs record``: bad files give one clear line, recovered logs exit 0."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import synthetic_agent as synthetic
from click.testing import CliRunner
from mcap.writer import Writer

from bbs_replay import BBSError, LogError, seconds
from bbs_replay.cli import main
from recorders.info import MISSION_KEYS
from recorders.reader import load
from recorders.recorder import McapRecorder


def run(*args: str) -> Any:
    return CliRunner().invoke(main, list(args))


def one_clear_line(result: Any) -> str:
    assert result.exit_code != 0
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1, result.output
    assert lines[0].startswith("Error: ")
    return str(lines[0])


def plain_mcap(path: Path) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("demo.Thing", "jsonschema", b"{}")
        cid = w.register_channel("/things", "json", sid)
        for i in range(50):
            w.add_message(cid, i * 100_000_000, b'{"i": 1}', i * 100_000_000)
        w.add_metadata("other", {"a": "b"})
        w.finish()


def test_missing_empty_and_garbage_files_give_one_line(tmp_path: Path) -> None:
    line = one_clear_line(run("info", str(tmp_path / "nope.mcap")))
    assert "no such file" in line
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert "empty" in one_clear_line(run("info", str(empty)))
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"this is not an mcap file at all\n" * 10)
    assert "not an MCAP file" in one_clear_line(run("info", str(garbage)))
    assert "directory" in one_clear_line(run("info", str(tmp_path)))
    for p in (tmp_path / "nope.mcap", empty, garbage):
        with pytest.raises(LogError):
            load(p)


def test_a_non_bbs_mcap_is_summarized_but_not_loaded(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    plain_mcap(path)
    result = run("info", str(path))
    assert result.exit_code == 0, result.output
    assert "not a bbs log" in result.output and "/things" in result.output
    data = json.loads(run("info", str(path), "--format", "json").output)
    assert data["kind"] == "mcap" and data["messages"] == 50
    assert data["topics"][0]["rate_hz"] == pytest.approx(10.0)
    with pytest.raises(LogError, match="not a bbs log"):
        load(path)


def test_a_newer_format_version_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "future.mcap"
    rec = McapRecorder(path)
    agent = synthetic.agent(1)
    import recorders.recorder as rmod

    original = rmod.RunConfig.to_metadata

    def newer(self: Any) -> dict[str, str]:
        md = original(self)
        md["format_version"] = "99"
        return md

    rmod.RunConfig.to_metadata = newer  # type: ignore[method-assign]
    try:
        agent.run(seconds(1), sinks=[rec])
    finally:
        rmod.RunConfig.to_metadata = original  # type: ignore[method-assign]
    with pytest.raises(LogError, match="newer"):
        load(path)
    assert "newer" in one_clear_line(run("info", str(path)))


def test_info_json_has_the_documented_keys(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    synthetic.agent(2).run(seconds(5), seed=2, sinks=[McapRecorder(path)])
    result = run("info", str(path), "--format", "json")
    assert result.exit_code == 0
    data = json.loads(result.output)
    for key in ("path", "kind", "whole", "recovered", "recovery_note", "messages", "chunks",
                "compression", "start_ns", "end_ns", "duration_s", "topics", "schemas",
                "metadata", "bytes", "format_version", "package_version", "policy", "p_max",
                "supersede", "seed", "clock", "run_start_ns", "run_end_ns", "run_duration_s",
                "planned_duration_s", "scenario", "counts", "summary", "interrupted",
                "components", "mission"):  # fmt: skip
        assert key in data, key
    assert set(MISSION_KEYS) <= set(data["mission"])
    assert data["kind"] == "bbs" and data["whole"] and not data["recovered"]
    log = load(path)
    assert data["counts"]["votes"] == log.votes.height
    assert data["counts"]["outputs"] == log.outputs.height
    speed = next(c for c in data["components"] if c["name"] == "speed")
    assert speed["rate_hz"] == pytest.approx(20.0)
    assert speed["messages"] == log.outputs.filter(log.outputs["effector"] == "speed").height
    text = run("info", str(path))
    assert text.exit_code == 0 and "policy weighted" in text.output and "whole" in text.output


def test_record_writes_a_log_that_info_reads(tmp_path: Path) -> None:
    pytest.importorskip("bbs_replay.sim")
    out = tmp_path / "rec.mcap"
    result = run("record", "-o", str(out), "--duration", "20", "--seed", "4")
    assert result.exit_code == 0, result.output
    assert "recorded 20.00 s" in result.output
    log = load(out)
    assert log.config.seed == 4 and log.votes.height > 100 and log.geometry is not None
    assert log.mission is not None and "buoys_passed" in log.mission
    data = json.loads(run("info", str(out), "--format", "json").output)
    assert data["mission"]["buoys_total"] == log.mission["buoys_total"]
    assert isinstance(data["mission"]["docked"], bool)
    bad = run("record", "-o", str(out), "--force", "--policy", "no_such_policy")
    one_clear_line(bad)
    assert "no_such_policy" in bad.output
    one_clear_line(run("record", "-o", str(tmp_path / "nodir" / "x.mcap")))
    one_clear_line(run("record", "-o", str(out), "--force", "--scenario", "nope"))


def test_record_interrupted_finishes_the_file_and_exits_130(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sim = pytest.importorskip("bbs_replay.sim")
    real_build = sim.build

    def build(*a: Any, **kw: Any) -> Any:
        setup = real_build(*a, **kw)
        step, n = setup.world.step, {"i": 0}

        def interrupting_step(t_ns: int, dt_ns: int) -> None:
            n["i"] += 1
            if n["i"] == 1500:
                raise KeyboardInterrupt
            step(t_ns, dt_ns)

        setup.world.step = interrupting_step
        return setup

    monkeypatch.setattr(sim, "build", build)
    out = tmp_path / "int.mcap"
    result = run("record", "-o", str(out))
    assert result.exit_code == 130, result.output
    assert "interrupted at t=14.99 s" in result.output
    log = load(out)
    assert not log.recovered and log.votes.height > 0
    assert f"{log.votes.height} votes" in result.output
    assert json.loads(run("info", str(out), "--format", "json").output)["interrupted"] is True
    assert issubclass(LogError, BBSError)


def test_every_info_json_key_is_documented(tmp_path: Path) -> None:
    doc = (Path(__file__).parents[1] / "docs" / "json-outputs.md").read_text()
    section = doc.split("## bbs info", 1)[1].split("\n## ", 1)[0]
    path = tmp_path / "run.mcap"
    synthetic.agent(3).run(seconds(2), seed=3, sinks=[McapRecorder(path)])
    data = json.loads(run("info", str(path), "--format", "json").output)
    for key in data:
        assert f"`{key}`" in section, key
    for key in data["topics"][0]:
        assert f"`{key}`" in section, key
    for key in data["components"][0]:
        assert f"`{key}`" in section, key


def test_measured_rates_are_over_the_runs_duration(tmp_path: Path) -> None:
    """A 1 Hz behavior in a 10 s run: 10 votes over 10 s is 1 Hz, though its messages span
    only 9 s (issue 11: the rate was divided by the message span)."""
    from conftest import Fixed

    from bbs_replay import Agent, Ballot, Effector, hz

    agent = Agent()
    agent.add(Fixed("slow", hz(1), [Ballot("out", 1.0, 1.0, seconds(2))]),
              Effector("out", hz(1)))  # fmt: skip
    path = tmp_path / "slow.mcap"
    with McapRecorder(path) as rec:
        agent.run(seconds(10), seed=0, sinks=[rec])
    res = run("info", str(path), "--format", "json")
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    comp = {c["name"]: c for c in doc["components"]}
    assert comp["slow"]["messages"] == 10
    assert comp["slow"]["measured_rate_hz"] == pytest.approx(10 / doc["run_duration_s"])
    assert doc["run_duration_s"] == pytest.approx(10.0)
