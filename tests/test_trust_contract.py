"""A log that breaks the contract is read with a word: the reader names every problem,
``bbs doctor`` counts each with its first example and exits 1, ``bbs info`` shows the counts,
and replay and report warn (docs/log-format.md, "What bbs doctor checks")."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from google.protobuf import descriptor_pb2
from mcap.writer import Writer

from bbs_replay.cli import main
from bbs_replay.errors import LogError
from recorders.reader import load
from recorders.schemas import EFFECTOR_OUTPUT, VOTE, SchemaSet

S = 1_000_000_000


def agent_json(**effector: Any) -> dict[str, Any]:
    eff = {"name": "speed", "kind": "effector", "period_ns": S // 10, "lo": 0.0, "hi": 2.0,
           "idle": {"rule": "fixed", "value": 0.0}} | effector  # fmt: skip
    return {"p_max": 100.0, "components": [
        {"name": "cruise", "kind": "behavior", "period_ns": S // 2},
        {"name": "brake", "kind": "behavior", "period_ns": S // 10},
        {k: v for k, v in eff.items() if v is not None or k == "lo"},
    ]}  # fmt: skip


def good_votes() -> list[dict[str, Any]]:
    return [
        {"behavior": "cruise", "effector": "speed", "value": 1.5, "priority": 1.0,
         "lifetime_ns": S // 2, "seq": i, "arrival_ns": i * S // 10, "cast_ns": i * S // 10}
        for i in range(20)
    ]  # fmt: skip


def good_outputs() -> list[dict[str, Any]]:
    return [
        {"effector": "speed", "t_ns": i * S // 10, "value": 1.5, "mode": 1, "n_live": 1}
        for i in range(20)
    ]


def write_log(
    path: Path, *, votes: list[dict[str, Any]] | None = None,
    outputs: list[dict[str, Any]] | None = None, agent: dict[str, Any] | None = None,
    run: dict[str, str] | None = None, log_time: Callable[[dict[str, Any]], int] | None = None,
    output_schema: bytes | None = None,
    publish_time: Callable[[dict[str, Any]], int] | None = None,
    output_log_time: Callable[[dict[str, Any]], int] | None = None,
) -> Path:  # fmt: skip
    """A bbs log written with plain ``mcap``, records as given (no runtime checks)."""
    schemas = SchemaSet()
    vote_cls, out_cls = schemas.message_class(VOTE), schemas.message_class(EFFECTOR_OUTPUT)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="bbs", library="test")
        w.add_metadata("bbs.run", {
            "format_version": "1", "policy": "weighted", "p_max": "100.0", "supersede": "true",
            "seed": "0", "agent": json.dumps(agent if agent is not None else agent_json()),
        } | (run or {}))  # fmt: skip
        vs = w.register_schema(VOTE, "protobuf", schemas.descriptor_set(VOTE))
        out_fds = output_schema or schemas.descriptor_set(EFFECTOR_OUTPUT)
        os_ = w.register_schema(EFFECTOR_OUTPUT, "protobuf", out_fds)
        chans: dict[str, int] = {}

        def channel(topic: str, schema: int) -> int:
            if topic not in chans:
                chans[topic] = w.register_channel(topic, "protobuf", schema)
            return chans[topic]

        for v in good_votes() if votes is None else votes:
            topic = f"/bbs/votes/{v['effector']}/{v['behavior']}"
            ch = channel(topic, vs)
            t = log_time(v) if log_time else v["arrival_ns"]
            pt = publish_time(v) if publish_time else v["cast_ns"]
            w.add_message(ch, log_time=t, publish_time=pt,
                          data=vote_cls(**v).SerializeToString())  # fmt: skip
        for o in good_outputs() if outputs is None else outputs:
            topic = f"/bbs/effectors/{o['effector']}"
            ch = channel(topic, os_)
            t = output_log_time(o) if output_log_time else o["t_ns"]
            w.add_message(ch, log_time=t, publish_time=o["t_ns"],
                          data=out_cls(**o).SerializeToString())  # fmt: skip
        w.add_metadata("bbs.summary", {"interrupted": "false", "mission": "{}"})
        w.finish()
    return path


def checks(path: Path) -> dict[str, int]:
    return {p.check: p.count for p in load(path).problems}


def test_a_log_that_keeps_the_contract_has_no_problems(tmp_path: Path) -> None:
    path = write_log(tmp_path / "good.mcap")
    assert checks(path) == {}
    result = CliRunner().invoke(main, ["doctor", str(path)])
    assert result.exit_code == 0 and "keeps the contract" in result.output


def _vote(**kw: Any) -> list[dict[str, Any]]:
    votes = good_votes()
    votes[5] = votes[5] | kw
    return votes


@pytest.mark.parametrize(
    ("kwargs", "check", "count"),
    [
        ({"votes": _vote(priority=150.0)}, "vote_priority", 1),
        ({"votes": _vote(lifetime_ns=-5)}, "vote_lifetime", 1),
        ({"votes": _vote(seq=4)}, "vote_seq", 1),  # a duplicate
        ({"votes": [v | {"seq": 100 - v["seq"]} for v in good_votes()]}, "vote_seq", 19),
        ({"votes": _vote(behavior="Brake")}, "name", 1),
        ({"votes": _vote(cast_ns=10 * S)}, "vote_times", 1),
        ({"log_time": lambda v: v["arrival_ns"] + (7 if v["seq"] == 3 else 0)},
         "arrival_log_time", 1),
        ({"publish_time": lambda v: v["cast_ns"] + (3 if v["seq"] in (2, 6) else 0)},
         "arrival_log_time", 2),
        ({"output_log_time": lambda o: o["t_ns"] + (5 if o["t_ns"] > 15 * S // 10 else 0)},
         "arrival_log_time", 4),
        ({"agent": agent_json() | {"p_max": 50.0}}, "p_max", 1),
        ({"agent": agent_json(idle=None)}, "effector_idle", 1),
        ({"votes": _vote(effector="rudder")}, "effector_unknown", 1),
        ({"votes": _vote(behavior="ghost")}, "behavior_unknown", 1),
        ({"outputs": []}, "no_outputs", 1),
        ({"outputs": [o | {"mode": 7} for o in good_outputs()]}, "output_mode", 20),
        ({"outputs": [o | {"value": 5.0} for o in good_outputs()]}, "output_value", 20),
    ],
    ids=["priority>p_max", "lifetime<=0", "duplicate-seq", "decreasing-seq", "upper-case",
         "cast-after-arrival", "arrival-vs-log_time", "cast-vs-publish_time",
         "t_ns-vs-log_time", "p_max-disagrees", "no-idle",
         "unknown-effector", "unknown-behavior", "no-outputs", "mode-7", "output-outside-range"],
)  # fmt: skip
def test_each_contract_break_is_named_and_counted(
    tmp_path: Path, kwargs: dict[str, Any], check: str, count: int
) -> None:
    path = write_log(tmp_path / "bad.mcap", **kwargs)
    assert checks(path).get(check) == count, checks(path)
    result = CliRunner().invoke(main, ["doctor", str(path), "--format", "json"])
    assert result.exit_code == 1
    rep = json.loads(result.stdout)
    problem = next(p for p in rep["problems"] if p["check"] == check)
    assert problem["count"] == count and problem["example"] and problem["meaning"]
    info = json.loads(CliRunner().invoke(main, ["info", str(path), "--format", "json"]).stdout)
    assert info["problems"][check] == count
    replay = CliRunner().invoke(main, ["replay", str(path)])
    assert replay.exit_code == 0, replay.output
    assert f"breaks the log contract: {check}" in replay.stderr


def test_lo_null_is_one_line(tmp_path: Path) -> None:
    path = write_log(tmp_path / "null.mcap", agent=agent_json(lo=None))
    with pytest.raises(LogError, match=r"component 'speed': lo is null"):
        load(path)
    result = CliRunner().invoke(main, ["replay", str(path)])
    assert result.exit_code == 1 and "lo is null" in result.output


def test_votes_without_outputs_say_there_is_nothing_to_compare(tmp_path: Path) -> None:
    path = write_log(tmp_path / "silent.mcap", outputs=[])
    result = CliRunner().invoke(main, ["replay", str(path)])
    assert result.exit_code == 0
    assert "nothing to compare" in result.stdout and "nothing to compare" in result.stderr
    assert "0.000" not in result.stdout
    rows = json.loads(CliRunner().invoke(main, ["replay", str(path), "--format",
                                                "json"]).stdout)["rows"]  # fmt: skip
    assert rows[0]["ticks"] == 0 and rows[0]["max_abs_diff"] is None


def test_an_enum_the_schema_names_differently_is_read_by_its_name(tmp_path: Path) -> None:
    schemas = SchemaSet()
    fds = descriptor_pb2.FileDescriptorSet.FromString(schemas.descriptor_set(EFFECTOR_OUTPUT))
    for fd in fds.file:
        for m in fd.message_type:
            for e in m.enum_type:
                if e.name == "Mode":  # a robot whose enum swaps FUSED and OVERRIDE
                    for v in e.value:
                        v.name = {"FUSED": "OVERRIDE", "OVERRIDE": "FUSED"}.get(v.name, v.name)
    path = write_log(tmp_path / "enum.mcap", output_schema=fds.SerializeToString())
    log = load(path)
    assert set(log.outputs["mode"].to_list()) == {"OVERRIDE"}  # number 1, named OVERRIDE there
    assert {p.check for p in log.problems} >= {"mode_enum"}
