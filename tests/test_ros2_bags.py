"""ROS 2 bags in and out: ``bbs import`` of the fixture bag replays bit for bit under
``twist_mux``, a bag without the mux output still imports, export then import gives the same
outputs, bad input is one clear line, and report, view and info work on an imported log."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from click.testing import CliRunner
from ros2_support import ROS2, SYSTEM_CONFIG, twist, write_bag

from bbs_replay.cli import main
from bbs_replay.replay import compare, replay_log
from recorders.reader import load
from recorders.ros2 import MuxConfigError, import_bag, load_config
from recorders.ros2.config import parse_config

BAG = ROS2 / "twist_mux_bag"
CONFIG = ROS2 / "twist_mux.yaml"
S = 1_000_000_000


def run(*args: str) -> tuple[int, str, str]:
    res = CliRunner().invoke(main, list(args))
    return res.exit_code, res.stdout, res.stderr


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ros2") / "imported.mcap"
    code, _, err = run("import", str(BAG), "--twist-mux", str(CONFIG), "-o", str(out))
    assert code == 0, err
    return out


def test_the_fixture_bag_is_what_the_reference_model_publishes() -> None:
    sys.path.insert(0, str(ROS2))
    import make_twist_mux_bag as gen

    mux = gen.run_model(gen.messages())
    from recorders.ros2.bagin import open_bag, twist_values

    reader = open_bag(BAG)
    try:
        conns = [c for c in reader.connections if c.topic == "/cmd_vel_out"]
        got = [twist_values(reader.deserialize(raw, c.msgtype), c.msgtype)
               for c, _, raw in reader.messages(connections=conns)]  # fmt: skip
    finally:
        reader.close()
    assert got == [v for _, _, v in mux.published]
    names = {n for _, n, _ in mux.published}
    assert "docking" not in names  # priority 0
    assert {"navigation", "joystick", "tablet", "keyboard", "recovery"} <= names


def test_import_maps_inputs_locks_sensors_and_skips_the_rest(imported: Path) -> None:
    log = load(imported)
    cfg = log.config
    assert cfg.policy == "twist_mux" and cfg.p_max == 255.0
    assert list(cfg.behaviors) == ["docking", "joystick", "keyboard", "navigation", "recovery",
                                   "tablet"]  # fmt: skip
    assert [b.rank for b in cfg.behaviors.values()] == list(range(6))
    assert list(cfg.effectors) == ["linear_x", "linear_y", "angular_z"]
    assert all(e.event_driven and e.sensors == ("lock_pause", "lock_watchdog")
               for e in cfg.effectors.values())  # fmt: skip
    assert set(log.readings) == {"lock_pause", "lock_watchdog", "battery"}
    ros2 = cfg.agent["ros2"]
    assert ros2["inputs"]["tablet"]["topic"] == "/tab_vel"
    assert "/status" in ros2["skipped"]
    assert ros2["output"] == {"topic": "/cmd_vel_out", "present": True, "messages": 190,
                              "matched": 190, "match_window_ns": 50_000_000}  # fmt: skip
    # one vote per input message and effector; the output at the input's own arrival
    assert log.votes.height == 3 * 318
    assert log.outputs.height == 3 * 190


def test_replay_under_twist_mux_reproduces_the_bags_output_bit_for_bit(imported: Path) -> None:
    log = load(imported)
    for ticks in ("logged", "arrivals"):
        for eff, rep in replay_log(log, "twist_mux", ticks=ticks).items():
            live = log.outputs.filter(pl.col("effector") == eff)
            row = compare(live, rep, ticks_from=ticks, event_driven=True)
            assert row["matches_live"], (ticks, eff)
            if ticks == "logged":
                assert row["frac_changed"] == 0.0 and row["frac_mode_changed"] == 0.0
                assert rep.winner == live["winner"].to_list()
    weighted = replay_log(log, "weighted")["linear_x"]
    live = log.outputs.filter(pl.col("effector") == "linear_x")
    assert compare(live, weighted)["frac_changed"] > 0.5


def test_bbs_replay_report_view_and_info_work_on_an_imported_log(
    imported: Path, tmp_path: Path
) -> None:
    code, out, err = run("replay", str(imported), "--policy", "twist_mux", "--policy",
                         "weighted", "--format", "json")  # fmt: skip
    assert code == 0, err
    rows = {(r["effector"], r["policy"]): r for r in json.loads(out)["rows"]}
    assert rows[("linear_x", "twist_mux")]["matches_live"] is True
    assert rows[("linear_x", "weighted")]["matches_live"] is False
    code, out, err = run("replay", str(imported), "--policy", "twist_mux", "--ticks", "arrivals")
    assert code == 0 and "yes" in out, err
    code, out, err = run("report", str(imported), "--policy", "weighted")
    assert code == 0 and "navigation" in out, err
    code, out, err = run("view", str(imported), "-o", str(tmp_path / "run.rrd"))
    assert code == 0 and (tmp_path / "run.rrd").stat().st_size > 0, err
    code, out, err = run("info", str(imported))
    assert code == 0 and "on arrival" in out
    info = json.loads(run("info", str(imported), "--format", "json")[1])
    comps = {c["name"]: c for c in info["components"]}
    assert comps["linear_x"]["trigger"] == "arrival" and comps["linear_x"]["rate_hz"] is None
    assert comps["linear_x"]["sensors"] == ["lock_pause", "lock_watchdog"]
    assert comps["navigation"]["rank"] == 3 and "trigger" not in comps["navigation"]


def test_a_bag_without_the_output_topic_imports_and_replays_at_ticks_given(
    tmp_path: Path,
) -> None:
    (tmp_path / "mux.yaml").write_text(SYSTEM_CONFIG)
    t0 = 5 * S
    msgs = [(t0 + k * 100_000_000, "/vel_1", twist(2.0)) for k in range(10)]
    msgs += [(t0 + k * 50_000_000, "/lock_1", False) for k in range(20)]
    bag = write_bag(tmp_path / "bag", msgs)
    code, out, err = run("import", str(bag), "--twist-mux", str(tmp_path / "mux.yaml"),
                         "-o", str(tmp_path / "run.mcap"))  # fmt: skip
    assert code == 0, err
    assert "no /cmd_vel_out in the bag" in out
    log = load(tmp_path / "run.mcap")
    assert log.outputs.height == 0
    at = replay_log(log, "twist_mux", ticks="arrivals")["linear_x"]
    assert len(at.t_ns) == 10 and set(at.value.tolist()) == {2.0}
    periodic = replay_log(log, "twist_mux", ticks=20_000_000)["linear_x"]
    assert len(periodic.t_ns) == 1 + (19 * 50_000_000) // 20_000_000
    code, out, err = run("replay", str(tmp_path / "run.mcap"), "--policy", "twist_mux",
                         "--ticks", "50hz", "--format", "json")  # fmt: skip
    assert code == 0, err
    row = json.loads(out)["rows"][0]
    assert row["ticks_from"] == "period_ns=20000000" and row["matches_live"] is None
    assert row["published"] > 0 and row["max_abs_diff"] is None


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("policy", ["twist_mux", "weighted"])
def test_export_then_import_gives_back_the_same_outputs(
    imported: Path, tmp_path: Path, policy: str, storage: str
) -> None:
    bag = tmp_path / "out_bag"
    code, out, err = run("export", str(imported), "--policy", policy, "-o", str(bag),
                         "--storage", storage)  # fmt: skip
    assert code == 0, err
    assert "190 Twist messages" in out
    again = tmp_path / "again.mcap"
    code, _, err = run("import", str(bag), "--twist-mux", str(CONFIG), "-o", str(again))
    assert code == 0, err
    log, back = load(imported), load(again)
    assert back.votes.drop("seq").equals(log.votes.drop("seq"))
    for eff, rep in replay_log(log, policy).items():
        got = back.outputs.filter(pl.col("effector") == eff)
        assert got["t_ns"].to_list() == rep.t_ns.tolist()
        assert np.array_equal(got["value"].to_numpy().view(np.int64), rep.value.view(np.int64))
    if policy == "twist_mux":  # and it is still twist_mux's own output
        assert back.outputs.select("t_ns", "value").equals(log.outputs.select("t_ns", "value"))


def test_export_of_a_boat_log_maps_effectors_to_twist_fields(tmp_path: Path) -> None:
    log = tmp_path / "boat.mcap"
    assert run("record", "-o", str(log), "--duration", "2")[0] == 0
    code, _, err = run("export", str(log), "--policy", "weighted", "-o", str(tmp_path / "b"))
    assert code != 0 and "--field linear_x=EFFECTOR" in err
    effs = list(load(log).config.effectors)
    code, out, err = run("export", str(log), "--policy", "weighted", "-o", str(tmp_path / "b"),
                         "--field", f"linear_x={effs[0]}")  # fmt: skip
    assert code == 0 and "Twist messages" in out, err


# --------------------------------------------------------------------------- bad input


def one_line(err: str) -> bool:
    return "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_not_a_bag_is_one_clear_line(tmp_path: Path) -> None:
    for bad in (tmp_path / "notes.txt", tmp_path / "junk.mcap", tmp_path / "emptydir"):
        if bad.suffix:
            bad.write_text("hello")
        else:
            bad.mkdir()
        code, _, err = run("import", str(bad), "--twist-mux", str(CONFIG), "-o",
                           str(tmp_path / "x.mcap"))  # fmt: skip
        assert code != 0 and one_line(err) and "not a ROS bag" in err, err
    code, _, err = run("import", str(tmp_path / "missing"), "--twist-mux", str(CONFIG), "-o",
                       str(tmp_path / "x.mcap"))  # fmt: skip
    assert code != 0 and one_line(err)


def test_a_config_without_topics_is_one_clear_line(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("twist_mux:\n  ros__parameters:\n    locks: {}\n")
    code, _, err = run("import", str(BAG), "--twist-mux", str(cfg), "-o", str(tmp_path / "x.mcap"))
    assert code != 0 and one_line(err) and "no 'topics'" in err
    cfg.write_text("topics: {a: {topic: x, priority: 1}}\n")
    code, _, err = run("import", str(BAG), "--twist-mux", str(cfg), "-o", str(tmp_path / "x.mcap"))
    assert code != 0 and one_line(err) and "no 'timeout'" in err
    cfg.write_text("topics: [unclosed\n")
    code, _, err = run("import", str(BAG), "--twist-mux", str(cfg), "-o", str(tmp_path / "x.mcap"))
    assert code != 0 and one_line(err) and "not valid YAML" in err


def test_a_topic_with_another_message_type_is_one_clear_line(tmp_path: Path) -> None:
    cfg = tmp_path / "mux.yaml"
    cfg.write_text(SYSTEM_CONFIG)
    bag = write_bag(tmp_path / "bag", [(S, "/vel_1", "not a twist"), (S, "/lock_1", True)])
    code, _, err = run("import", str(bag), "--twist-mux", str(cfg), "-o", str(tmp_path / "x.mcap"))
    assert code != 0 and one_line(err)
    assert "input 'input1' topic /vel_1 has type std_msgs/msg/String" in err
    bag2 = write_bag(tmp_path / "bag2", [(S, "/vel_1", twist(1.0)), (S, "/lock_1", 1.5)])
    code, _, err = run("import", str(bag2), "--twist-mux", str(cfg), "-o", str(tmp_path / "y.mcap"))
    assert code != 0 and one_line(err) and "lock 'emergency_255'" in err


# --------------------------------------------------------------------------- config forms


def test_config_forms_and_order() -> None:
    nested = {"robot": {"twist_mux": {"ros__parameters": {"topics": {
        "b": {"topic": "vb", "timeout": 0.5, "priority": 1},
        "a": {"topic": "va", "timeout": 1, "priority": 300},
    }}}}}  # fmt: skip
    cfg = parse_config(nested)
    assert [i.name for i in cfg.inputs] == ["a", "b"] and cfg.form == "ros2"
    assert cfg.inputs[0].priority == 255 and cfg.inputs[0].timeout_ns == S  # clamped
    plain = parse_config({"topics": [{"name": "b", "topic": "vb", "timeout": 0.3,
                                      "priority": 1},
                                     {"name": "a", "topic": "va", "timeout": 0.0,
                                      "priority": 2}]})  # fmt: skip
    assert [i.name for i in plain.inputs] == ["b", "a"] and plain.form == "ros1"
    assert plain.inputs[0].timeout_ns == 300_000_000
    with pytest.raises(MuxConfigError, match="priority must be an integer"):
        parse_config({"topics": {"a": {"topic": "x", "timeout": 0.5, "priority": 1.5}}})
    assert [i.name for i in load_config(CONFIG).inputs][:2] == ["docking", "joystick"]


def test_sqlite_bags_import_too(tmp_path: Path) -> None:
    (tmp_path / "mux.yaml").write_text(SYSTEM_CONFIG)
    msgs = [(S + k * 100_000_000, "/vel_3", twist(0.0, 1.0)) for k in range(5)]
    bag = write_bag(tmp_path / "bag", msgs, storage="sqlite3")
    rep = import_bag(bag, tmp_path / "mux.yaml", tmp_path / "run.mcap")
    assert rep.inputs["input3"] == 5 and rep.missing_inputs == ["input1 (/vel_1)",
                                                                "input2 (/vel_2)"]  # fmt: skip


def test_every_import_json_key_is_documented(tmp_path: Path) -> None:
    doc = (Path(__file__).parents[1] / "docs" / "json-outputs.md").read_text()
    section = doc.split("## bbs import\n", 1)[1].split("\n## ", 1)[0]
    code, out, err = run("import", str(BAG), "--twist-mux", str(CONFIG), "-o",
                         str(tmp_path / "x.mcap"), "--format", "json")  # fmt: skip
    assert code == 0, err
    missing = [k for k in json.loads(out) if f"`{k}`" not in section]
    assert not missing


def test_the_readme_ros2_tour_runs_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import re
    import shlex
    import shutil

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    part = readme.split("ROS 2 bags (`docs/ros2.md`)", 1)[1]
    block = re.search(r"```sh\n(.*?)```", part, flags=re.S)
    assert block is not None
    lines = [ln.split("#", 1)[0].strip() for ln in block.group(1).splitlines()]
    commands = [shlex.split(ln)[1:] for ln in lines if ln.startswith("bbs ")]
    assert [c[0] for c in commands] == ["import", "replay", "export"]
    shutil.copytree(ROS2, tmp_path / "fixtures" / "ros2")
    monkeypatch.chdir(tmp_path)
    for args in commands:
        code, out, err = run(*args)
        assert code == 0, (args, out, err)
    assert (tmp_path / "weighted_bag" / "metadata.yaml").exists()


def test_a_report_leaves_never_expiring_votes_out_of_the_mean_lifetime(imported: Path) -> None:
    from analyzers.report import build_report

    log = load(imported)
    rows = build_report(log, shapley=False, with_seed_claim=False)["rows"]
    life = {r["behavior"]: r["mean_lifetime_s"] for r in rows
            if r["effector"] == "linear_x" and r["votes"]}  # fmt: skip
    # recovery's timeout is 0: its votes never expire (lifetime 2**62 ns), so it has no mean
    # (not 4.6e9 s); the others' timeouts are 0.3-0.5 s
    never = log.votes.filter(pl.col("behavior") == "recovery")["lifetime_ns"]
    assert never.len() > 0 and (never == 2**62).all()
    assert life["recovery"] is None
    others = [v for b, v in life.items() if b != "recovery"]
    assert others and all(0.0 < v < 0.501 for v in others), life
