"""``bbs replay`` and ``bbs policies`` on real MCAP files: output formats and bad input."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import polars as pl
import pytest
from click.testing import CliRunner

from bbs_replay.cli import main
from bbs_replay.sim import build, load_scenario
from recorders.recorder import McapRecorder


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    setup = build(load_scenario("default"), seed=2)
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    with McapRecorder(path, geometry=setup.world.geometry()) as rec:
        setup.agent.run(
            setup.duration_ns,
            seed=setup.seed,
            sinks=[rec],
            world=setup.world,
            physics_period_ns=setup.physics_period_ns,
            scenario=setup.scenario.text,
        )
    return path


def run(*args: str) -> tuple[int, str, str]:
    res = CliRunner().invoke(main, list(args))
    return res.exit_code, res.stdout, res.stderr


def test_replay_json_rows_have_the_documented_keys(sim_log: Path) -> None:
    code, out, _ = run(
        "replay", str(sim_log), "--policy", "weighted", "--policy", "plain_mean", "--format", "json"
    )
    assert code == 0
    doc = json.loads(out)
    assert doc["open_loop"] is True and "open-loop" in doc["note"]
    keys = {
        "effector",
        "policy",
        "ticks",
        "max_abs_diff",
        "mean_abs_diff",
        "rms_diff",
        "frac_changed",
        "first_divergence_ns",
    }
    assert {(r["effector"], r["policy"]) for r in doc["rows"]} == {
        ("speed", "weighted"),
        ("speed", "plain_mean"),
        ("turn_rate", "weighted"),
        ("turn_rate", "plain_mean"),
    }
    for r in doc["rows"]:
        assert keys <= set(r)
        if r["policy"] == "weighted":  # the live policy: bit for bit
            assert r["max_abs_diff"] == 0.0 and r["first_divergence_ns"] is None
        else:
            assert r["max_abs_diff"] > 0 and r["frac_changed"] > 0


def test_replay_text_says_it_is_open_loop_and_fits_100_columns(sim_log: Path) -> None:
    code, out, _ = run(
        "replay",
        str(sim_log),
        "--policy",
        "consume_once",
        "--drop",
        "wander",
        "--scale-lifetime",
        "0.5",
        "--add-latency",
        "avoid_obstacle=20ms",
    )
    assert code == 0
    assert "what-if: drop wander; scale lifetime of every behavior by 0.5; add 20 ms" in out
    assert "open-loop" in out
    assert all(len(line) <= 100 for line in out.splitlines())


def test_replay_csv_parquet_and_series(sim_log: Path, tmp_path: Path) -> None:
    code, out, _ = run("replay", str(sim_log), "--policy", "damn", "--format", "csv")
    assert code == 0 and out.splitlines()[0].startswith("effector,policy,ticks")
    pq = tmp_path / "rows.parquet"
    series = tmp_path / "ticks.parquet"
    code, _, _ = run(
        "replay",
        str(sim_log),
        "--policy",
        "decay",
        "--format",
        "parquet",
        "-o",
        str(pq),
        "--series",
        str(series),
    )
    assert code == 0
    assert pl.read_parquet(pq)["policy"].to_list() == ["decay", "decay"]
    ticks = pl.read_parquet(series)
    assert {"t_ns", "live_value", "value", "abs_diff", "mode", "live_mode"} <= set(ticks.columns)
    assert ticks.height > 1000


def test_the_default_policy_is_the_live_one(sim_log: Path) -> None:
    code, out, _ = run("replay", str(sim_log), "--format", "json")
    assert code == 0
    assert {r["policy"] for r in json.loads(out)["rows"]} == {"weighted"}


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--policy", "nope"], "unknown policy 'nope'"),
        (["--policy", "no_such_module:fn"], "cannot import module 'no_such_module'"),
        (["--drop", "ghost"], "--drop: the log has no behavior 'ghost'"),
        (["--set-priority", "wander=1000"], "--set-priority wander=1000.0: must be in [0, 100]"),
        (["--scale-lifetime", "0"], "--scale-lifetime *=0.0: factor must be in (0, 1e+06]"),
        (["--set-priority", "wander"], "expected NAME=VALUE"),
        (["--set-priority", "wander=abc"], "is not a number"),
        (["--add-latency", "wander=5parsecs"], "is not a duration"),
        (["--effector", "rudder"], "no effector 'rudder'"),
        (["--format", "parquet"], "needs -o FILE"),
        (["--series", "x.txt"], "must end in .csv or .parquet"),
        (["--series", "/nonexistent/dir/x.csv"], "no such directory"),
        (["--format", "csv", "-o", "/nonexistent/dir/x.csv"], "no such directory"),
    ],
)
def test_bad_replay_input_is_one_clear_line(sim_log: Path, args: list[str], words: str) -> None:
    code, out, err = run("replay", str(sim_log), *args)
    assert code != 0
    assert words in err
    assert "Traceback" not in err + out


def test_a_missing_log_is_one_clear_line(tmp_path: Path) -> None:
    code, _, err = run("replay", str(tmp_path / "nothere.mcap"))
    assert code != 0 and "nothere.mcap" in err and "Traceback" not in err


def test_a_policy_from_an_entry_point(
    sim_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A package registering a policy under the ``bbs_replay.policies`` entry point group."""
    (tmp_path / "plugpol.py").write_text(
        "def halve(live, ctx):\n"
        '    """half the plain mean"""\n'
        "    return sum(v.value for v in live) / len(live) / 2 if live else None\n"
    )
    dist = tmp_path / "plugpol-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: plugpol\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[bbs_replay.policies]\nhalve = plugpol:halve\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    code, out, _ = run("policies")
    assert code == 0 and "halve" in out and "half the plain mean" in out
    code, out, err = run("replay", str(sim_log), "--policy", "halve", "--format", "json")
    assert code == 0, err
    assert {r["policy"] for r in json.loads(out)["rows"]} == {"halve"}
    sys.modules.pop("plugpol", None)


@pytest.mark.parametrize("command", ["replay", "policies"])
def test_every_json_key_is_documented(sim_log: Path, command: str) -> None:
    doc = (Path(__file__).parents[1] / "docs" / "json-outputs.md").read_text()
    section = doc.split(f"## bbs {command}\n", 1)[1].split("\n## ", 1)[0]
    args = [command, str(sim_log)] if command == "replay" else [command]
    code, out, _ = run(*args, "--format", "json")
    assert code == 0
    doc_json = json.loads(out)
    rows = doc_json["rows"] if command == "replay" else doc_json["policies"]
    keys = set(doc_json) | set(rows[0])
    if command == "replay":
        keys |= set(rows[0]["modes"])
    missing = sorted(k for k in keys if f"`{k}`" not in section)
    assert not missing


def test_an_effector_without_ticks_replays_and_reports_without_a_traceback(
    tmp_path: Path,
) -> None:
    """speed's first tick is at 5 ms: a 4 ms recording has votes but no speed tick."""
    log = tmp_path / "tiny.mcap"
    code, _, err = run("record", "-o", str(log), "--duration", "0.004")
    assert code == 0, err
    code, out, err = run("replay", str(log), "--format", "json")
    assert code == 0, err
    assert {r["ticks"] for r in json.loads(out)["rows"]} == {0}
    code, out, err = run("report", str(log))
    assert "Traceback" not in out + err
    assert code == 0 or "no effector tick" in err


def test_a_policy_object_from_a_user_module(
    sim_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """docs/policies.md: a module may export a bbs_replay.Policy under another name."""
    (tmp_path / "objpol.py").write_text(
        "from bbs_replay import Policy\n"
        "def fn(live, ctx):\n"
        "    return max((v.value for v in live), key=abs) if live else None\n"
        "loud = Policy('loud', fn, 'the loudest vote')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    code, out, err = run(
        "replay",
        str(sim_log),
        "--policy",
        "objpol:loud",
        "--policy",
        "weighted",
        "--format",
        "json",
    )
    assert code == 0, err
    assert [r["policy"] for r in json.loads(out)["rows"]][:2] == ["loud", "weighted"]
    code, out, err = run(
        "report", str(sim_log), "--policy", "objpol:loud", "--no-shapley", "--format", "json"
    )
    assert code == 0, err
    assert "loud" in {r["policy"] for r in json.loads(out)["rows"]}
    sys.modules.pop("objpol", None)


def test_series_works_for_any_mix_of_policies(sim_log: Path, tmp_path: Path) -> None:
    """weighted names no winner (a null column) and priority_wta always does: one file."""
    out = tmp_path / "mix.parquet"
    code, _, err = run("replay", str(sim_log), "--policy", "weighted", "--policy",
                       "priority_wta", "--series", str(out))  # fmt: skip
    assert code == 0, err
    df = pl.read_parquet(out)
    assert set(df["policy"].unique().to_list()) == {"weighted", "priority_wta"}
    assert df.schema["winner"] == pl.Utf8
    assert df.filter(pl.col("policy") == "priority_wta")["winner"].null_count() < df.height / 2
