"""``bbs report`` on a real MCAP file: formats, windows, policies and bad input."""

from __future__ import annotations

import io
import json
from pathlib import Path

import polars as pl
import pytest
from click.testing import CliRunner

from analyzers.influence import ROW_KEYS, influence_rows
from bbs_replay.cli import main
from bbs_replay.sim import build, load_scenario
from recorders.reader import load
from recorders.recorder import McapRecorder


@pytest.fixture(scope="module")
def mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    setup = build(load_scenario("default"), seed=4)
    path = tmp_path_factory.mktemp("report") / "run.mcap"
    with McapRecorder(path, geometry=setup.world.geometry()) as rec:
        setup.agent.run(setup.duration_ns, seed=setup.seed, sinks=[rec], world=setup.world,
                        physics_period_ns=setup.physics_period_ns,
                        scenario=setup.scenario.text)  # fmt: skip
    return path


def run(*args: str) -> tuple[int, str, str]:
    res = CliRunner().invoke(main, list(args))
    return res.exit_code, res.stdout, res.stderr


def test_text_report_fits_100_columns_and_has_every_section(mcap: Path) -> None:
    code, out, err = run("report", str(mcap), "--policy", "consume_once")
    assert code == 0, err
    assert max(len(line) for line in out.splitlines()) <= 100
    for part in ("speed under weighted (live)", "turn_rate under consume_once (re-fused)",
                 "Effectors: disagreement and chatter", "Mission", "Legs: who was in control",
                 "buoy 1 -> buoy 2", "The seed's claim", "track_buoy"):  # fmt: skip
        assert part in out


def test_json_report_keys_and_rows_match_the_library(mcap: Path) -> None:
    code, out, err = run("report", str(mcap), "--format", "json", "--policy", "priority_wta")
    assert code == 0, err
    rep = json.loads(out)
    assert {"rows", "effectors", "mission", "legs", "seed_claim", "window"} <= rep.keys()
    assert rep["policies"] == ["weighted", "priority_wta"]
    assert all(tuple(r) == ROW_KEYS for r in rep["rows"])
    assert {r["policy"] for r in rep["rows"]} == {"weighted", "priority_wta"}
    lib = influence_rows(load(mcap))
    got = {(r["effector"], r["behavior"]): r for r in rep["rows"] if r["policy"] == "weighted"}
    for r in lib:
        g = got[(r["effector"], r["behavior"])]
        assert g["weight_share"] == pytest.approx(r["weight_share"], abs=1e-12)
        assert g["shapley_mean"] == pytest.approx(r["shapley_mean"], abs=1e-12)
    assert rep["mission"]["buoys_total"] == 7
    legs = {r["leg"] for r in rep["legs"]}
    assert len(legs) == rep["mission"]["buoys_passed"] + 1
    assert {"rows", "summary", "findings"} <= rep["seed_claim"].keys()


def test_window_restricts_the_ticks(mcap: Path) -> None:
    code, out, err = run("report", str(mcap), "--format", "json", "--start", "10",
                         "--end", "20s", "--effector", "speed")  # fmt: skip
    assert code == 0, err
    rep = json.loads(out)
    assert rep["window"]["start_s"] == 10.0 and rep["window"]["end_s"] == 20.0
    assert {r["effector"] for r in rep["rows"]} == {"speed"}
    assert all(r["ticks"] == 100 for r in rep["rows"])  # 10 Hz for 10 s


def test_markdown_csv_and_parquet(mcap: Path, tmp_path: Path) -> None:
    code, out, _ = run("report", str(mcap), "--format", "markdown")
    assert code == 0 and "| behavior |" in out and "## Mission" in out
    code, out, _ = run("report", str(mcap), "--format", "csv")
    assert code == 0
    df = pl.read_csv(io.StringIO(out))
    assert tuple(df.columns) == ROW_KEYS and df.height > 0
    target = tmp_path / "rows.parquet"
    code, _, _ = run("report", str(mcap), "--format", "parquet", "-o", str(target))
    assert code == 0 and pl.read_parquet(target).height == df.height


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--start", "1000"], "outside the log"),
        (["--start", "30", "--end", "10"], "empty"),
        (["--effector", "rudder"], "no effector 'rudder'"),
        (["--policy", "no_such_policy"], "unknown policy 'no_such_policy'"),
        (["--format", "parquet"], "needs -o FILE"),
        (["--start", "soon"], "not a duration"),
    ],
)
def test_user_mistakes_give_one_clear_line(mcap: Path, args: list[str], message: str) -> None:
    code, out, err = run("report", str(mcap), *args)
    assert code != 0
    assert message in err
    assert "Traceback" not in err + out


def test_missing_file(tmp_path: Path) -> None:
    code, _, err = run("report", str(tmp_path / "none.mcap"))
    assert code != 0 and "none.mcap" in err and "Traceback" not in err


def test_json_keys_are_documented(mcap: Path) -> None:
    doc = (Path(__file__).parents[1] / "docs" / "json-outputs.md").read_text()
    section = doc.split("## bbs report", 1)[1].split("\n## ", 1)[0]
    code, out, _ = run("report", str(mcap), "--format", "json")
    assert code == 0
    rep = json.loads(out)
    keys = set(rep) | set(rep["rows"][0]) | set(rep["effectors"][0]) | set(rep["legs"][0])
    keys |= set(rep["seed_claim"]["rows"][0]) | set(rep["seed_claim"]["summary"][0])
    missing = sorted(k for k in keys if f"`{k}`" not in section)
    assert not missing
