"""The log toolbox: ``bbs cat``, ``bbs filter``, ``bbs merge``, ``bbs info --metadata``,
windows on ``replay`` and ``view``, one duration syntax, ``-o`` and ``--force``, ``-`` for
stdout, and every ``--format`` of every command."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import click
import polars as pl
import pytest
import synthetic_agent as synthetic
from click.testing import CliRunner
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from bbs_replay import seconds
from bbs_replay.cli import main
from bbs_replay.cli.params import Duration, build_what_if
from recorders.reader import load
from recorders.recorder import McapRecorder

DOCS = Path(__file__).parents[1] / "docs"
ROS2 = Path(__file__).parents[1] / "fixtures" / "ros2"


def run(*args: str) -> Any:
    return CliRunner().invoke(main, list(args))


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("toolbox") / "run.mcap"
    res = run("record", "-o", str(path), "--seed", "2", "--duration", "80s")
    assert res.exit_code == 0, res.output
    return path


@pytest.fixture(scope="module")
def plain_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A log without a world (the synthetic agent)."""
    path = tmp_path_factory.mktemp("toolbox") / "plain.mcap"
    synthetic.agent(3).run(seconds(3), seed=3, sinks=[McapRecorder(path)])
    return path


def rows(*args: str) -> list[dict[str, Any]]:
    res = run("replay", *args, "--format", "json")
    assert res.exit_code == 0, res.output
    return list(json.loads(res.stdout)["rows"])


# --------------------------------------------------------------------------- filter


@pytest.mark.parametrize(
    ("policy", "what_if"),
    [
        ("weighted", []),
        ("plain_mean", []),
        ("weighted_accumulate", []),
        ("decay", []),
        ("damn", []),
        ("priority_wta", []),
        ("weighted", ["--no-supersede"]),
        ("weighted", ["--drop", "wander", "--scale-priority", "cruise=0.5"]),
    ],
)
def test_a_filtered_window_replays_like_that_window_of_the_original(
    sim_log: Path, tmp_path: Path, policy: str, what_if: list[str]
) -> None:
    out = tmp_path / "win.mcap"
    res = run("filter", str(sim_log), "--start", "20s", "--end", "45.5s", "-o", str(out))
    assert res.exit_code == 0, res.output
    want = rows(str(sim_log), "--start", "20s", "--end", "45.5s", "--policy", policy, *what_if)
    got = rows(str(out), "--policy", policy, *what_if)
    assert got == want
    assert all(r["ticks"] > 0 for r in got)


def test_carried_votes_are_what_makes_the_filtered_window_exact(
    sim_log: Path, tmp_path: Path
) -> None:
    from bbs_replay.logcut import Selection, cut

    log = load(sim_log)
    a, b = seconds(20), seconds(45.5)
    c = cut(log, Selection(a, b))
    assert c.carried > 0
    early = c.log.votes.filter(pl.col("arrival_ns") < a)
    assert early.height == c.carried
    # without them the first ticks of the window would fuse fewer votes
    bare = cut(log, Selection(a, b), carry=False).log
    assert bare.votes.height == c.log.votes.height - c.carried


def test_a_filtered_log_is_whole_valid_and_says_what_it_kept(sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "sel.mcap"
    res = run("filter", str(sim_log), "--start", "10", "--end", "30", "--effector", "speed",
              "--behavior", "cruise", "--behavior", "avoid_obstacle", "-o", str(out))  # fmt: skip
    assert res.exit_code == 0, res.output
    # structure: every message decodes with mcap + mcap_protobuf alone; summary and footer
    factory = DecoderFactory()
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[factory])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n = sum(1 for _ in reader.iter_decoded_messages())
        assert n == summary.statistics.message_count > 0
        md = {m.name: m.metadata for m in reader.iter_metadata()}
    rec = md["bbs.filter"]
    assert json.loads(rec["effectors"]) == ["speed"]
    assert json.loads(rec["behaviors"]) == ["avoid_obstacle", "cruise"]
    assert set(json.loads(rec["dropped"])) >= {"turn_rate", "wander", "track_buoy"}
    assert int(rec["start_ns"]) == seconds(10) and int(rec["end_ns"]) == seconds(30)
    assert int(rec["carried_votes"]) > 0 and rec["carry_rule"]
    log = load(out)
    assert not log.recovered
    assert set(log.votes["behavior"].unique()) == {"cruise", "avoid_obstacle"}
    assert set(log.outputs["effector"].unique()) == {"speed"}
    assert log.config.effector_names() == ["speed"]
    t = log.outputs["t_ns"]
    assert t.min() >= seconds(10) and t.max() < seconds(30)  # type: ignore[operator]
    assert log.geometry is not None  # the world goes with the window
    # the selection is a what-if drop of the other behaviors, restricted to the window
    want = rows(str(sim_log), "--start", "10", "--end", "30", "--effector", "speed",
                "--drop", "wander", "--drop", "track_buoy", "--drop", "dock",
                "--drop", "keep_in_canal")  # fmt: skip
    assert rows(str(out)) == want


@pytest.mark.skipif(shutil.which("rerun", path=str(Path(sys.executable).parent)) is None,
                    reason="rerun-sdk's rerun command is not installed")  # fmt: skip
def test_a_filtered_log_passes_rerun_mcap_check(sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "win.mcap"
    assert (
        run("filter", str(sim_log), "--start", "5s", "--end", "15s", "-o", str(out)).exit_code == 0
    )
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    assert rerun is not None
    done = subprocess.run([rerun, "mcap", "check", str(out)], capture_output=True, text=True,
                          check=False, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "/bbs/votes/" in done.stdout


def test_filter_refuses_unknown_names_and_an_empty_window(sim_log: Path, tmp_path: Path) -> None:
    out = str(tmp_path / "x.mcap")
    res = run("filter", str(sim_log), "--behavior", "wandr", "-o", out)
    assert res.exit_code != 0 and "no behavior 'wandr'" in res.output
    assert "did you mean 'wander'" in res.output
    res = run("filter", str(sim_log), "--topic", "/bbs/vote/*", "-o", out)
    assert res.exit_code != 0 and "matches no topic" in res.output
    res = run("filter", str(sim_log), "--start", "20s", "--end", "10s", "-o", out)
    assert res.exit_code != 0 and "window is empty" in res.output
    assert "Traceback" not in res.output and not Path(out).exists()


# --------------------------------------------------------------------------- merge


def test_merging_two_windows_of_a_run_gives_the_joined_window(
    sim_log: Path, tmp_path: Path
) -> None:
    a, b, m = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "m.mcap"
    assert (
        run("filter", str(sim_log), "--start", "10s", "--end", "30s", "-o", str(a)).exit_code == 0
    )
    assert (
        run("filter", str(sim_log), "--start", "30s", "--end", "50s", "-o", str(b)).exit_code == 0
    )
    res = run("merge", str(b), str(a), "-o", str(m))
    assert res.exit_code == 0, res.output
    assert rows(str(m)) == rows(str(sim_log), "--start", "10s", "--end", "50s")
    md = json.loads(run("info", str(m), "--metadata", "--format", "json").stdout)["records"]
    assert json.loads(md["bbs.merge"]["sources"]) == [str(b), str(a)]


def test_merge_refuses_two_different_runs(sim_log: Path, tmp_path: Path) -> None:
    other = tmp_path / "other.mcap"
    assert run("record", "-o", str(other), "--seed", "5", "--duration", "3s").exit_code == 0
    res = run("merge", str(sim_log), str(other), "-o", str(tmp_path / "m.mcap"))
    assert res.exit_code != 0
    assert "different runs (seed" in res.output and "one run" in res.output


# --------------------------------------------------------------------------- cat


def test_cat_selects_like_filter_and_prints_json_lines(sim_log: Path) -> None:
    res = run("cat", str(sim_log), "--behavior", "wander", "--topic", "/bbs/votes/*",
              "--start", "10s", "--end", "20s", "--format", "jsonl")  # fmt: skip
    assert res.exit_code == 0, res.output
    recs = [json.loads(line) for line in res.stdout.splitlines()]
    assert recs and {r["type"] for r in recs} == {"vote"}
    assert {r["behavior"] for r in recs} == {"wander"}
    assert all(seconds(10) <= r["t_ns"] < seconds(20) for r in recs)
    assert [r["t_ns"] for r in recs] == sorted(r["t_ns"] for r in recs)
    res = run("cat", str(sim_log), "--end", "1s")
    assert res.exit_code == 0
    lines = res.stdout.splitlines()
    assert lines[0].split() == ["t_s", "topic", "record"]
    assert any("/bbs/effectors/speed" in ln and "FUSED" in ln for ln in lines)
    assert any("/bbs/sensors/position" in ln for ln in lines)


def test_every_cat_json_key_is_documented(sim_log: Path) -> None:
    doc = (DOCS / "json-outputs.md").read_text()
    section = doc.split("## bbs cat\n", 1)[1].split("\n## ", 1)[0]
    res = run("cat", str(sim_log), "--end", "2s", "--format", "json")
    data = json.loads(res.stdout)
    keys = set(data)
    types = set()
    for r in data["records"]:
        keys |= set(r)
        types.add(r["type"])
        if r["type"] == "world":
            keys |= set(r["data"]) | {k for m in r["data"]["movers"] for k in m}
    assert types == {"vote", "output", "event", "reading", "world"}
    assert not sorted(k for k in keys | types if f"`{k}`" not in section)


# --------------------------------------------------------------------------- info, view


def test_info_shows_how_the_agent_was_read(sim_log: Path) -> None:
    res = run("info", str(sim_log))
    assert res.exit_code == 0
    speed = next(ln for ln in res.stdout.splitlines() if ln.startswith("speed "))
    assert "range [0, 3]" in speed and "idle: fixed 0" in speed
    track = next(ln for ln in res.stdout.splitlines() if ln.startswith("track_buoy "))
    assert "5.00" in track and "latency 20 ms" in track and "on fault: disable" in track
    data = json.loads(run("info", str(sim_log), "--format", "json").stdout)
    comps = {c["name"]: c for c in data["components"]}
    assert comps["speed"]["lo"] == 0.0 and comps["speed"]["idle"] == {"rule": "fixed",
                                                                      "value": 0.0}  # fmt: skip
    assert comps["track_buoy"]["latency_ns"] == 20_000_000


def test_info_metadata_prints_the_agent_and_scenario_as_written(sim_log: Path) -> None:
    res = run("info", str(sim_log), "--metadata")
    assert res.exit_code == 0
    assert "== bbs.run" in res.stdout and "[scenario]" in res.stdout
    assert '"components": [' in res.stdout
    data = json.loads(run("info", str(sim_log), "--metadata", "--format", "json").stdout)
    assert set(data) == {"path", "records"}
    run_md = data["records"]["bbs.run"]
    assert run_md["scenario"].startswith("# The built-in scenario")
    assert json.loads(run_md["agent"])["components"]


def test_view_of_a_log_without_a_world_says_there_is_no_map(
    plain_log: Path, sim_log: Path, tmp_path: Path
) -> None:
    res = run("view", str(plain_log), "-o", str(tmp_path / "p.rrd"))
    assert res.exit_code == 0, res.output
    assert "no map" in res.stdout and "canal" not in res.stdout
    res = run("view", str(sim_log), "-o", str(tmp_path / "s.rrd"), "--start", "10s",
              "--end", "20s", "--policy", "plain_mean")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "canal map" in res.stdout


# --------------------------------------------------------------------------- options


DURATION_WORDS = ("duration", "start", "end", "latency", "interval", "timeout", "period")


def all_options() -> list[tuple[str, click.Option]]:
    out = []
    for name, cmd in sorted(main.commands.items()):
        for p in cmd.params:
            if isinstance(p, click.Option):
                out.append((name, p))
    return out


def test_every_duration_option_takes_the_same_forms() -> None:
    """Every option whose name says it is a time takes the one duration type; every such
    option reads 5s, 50ms, 1.5min, 200us, 1000ns, and a bare number as seconds."""
    forms = {"5s": 5 * 10**9, "50ms": 5 * 10**7, "1.5min": 90 * 10**9, "200us": 200_000,
             "1000ns": 1000, "2": 2 * 10**9, "0.25": 250_000_000}  # fmt: skip
    checked = []
    for cmd, opt in all_options():
        name = opt.name or ""
        if any(w in name for w in DURATION_WORDS) and name != "add_latency":
            assert isinstance(opt.type, Duration), f"bbs {cmd} {opt.opts[0]} is not a Duration"
        if isinstance(opt.type, Duration):
            for text, ns in forms.items():
                assert opt.type.convert(text, opt, None) == ns, (cmd, opt.opts[0], text)
            with pytest.raises(click.BadParameter):
                opt.type.convert("5 parsecs", opt, None)
            checked.append(f"{cmd} {opt.opts[0]}")
    assert {"record --duration", "report --start", "replay --end", "view --start",
            "cat --start", "filter --end"} <= set(checked)  # fmt: skip
    # the composite what-if option ([B=]DUR) reads the same forms
    for text, ns in forms.items():
        wi = build_what_if((), (), (), (), (f"wander={text}",), None, None)
        assert wi.add_latency_ns == {"wander": ns}


def test_record_takes_a_duration_with_a_unit(tmp_path: Path) -> None:
    out = tmp_path / "r.mcap"
    res = run("record", "-o", str(out), "--duration", "1.5s")
    assert res.exit_code == 0, res.output
    assert "recorded 1.50 s" in res.output
    res = run("record", "-o", str(tmp_path / "z.mcap"), "--duration", "0s")
    assert res.exit_code != 0 and "too short" in res.output


def test_o_refuses_to_overwrite_a_log_without_force(sim_log: Path, tmp_path: Path) -> None:
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"precious")
    for args in (
        ["record", "--duration", "1s"],
        ["filter", str(sim_log), "--end", "1s"],
        ["merge", str(sim_log), str(sim_log)],
    ):
        res = run(*args, "-o", str(existing))
        assert res.exit_code != 0 and "exists; pass --force" in res.output, args
        assert existing.read_bytes() == b"precious"
        res = run(*args, "-o", str(existing), "--force")
        assert res.exit_code == 0, (args, res.output)
        assert not load(existing).recovered
        existing.write_bytes(b"precious")


def test_dash_is_standard_output(sim_log: Path) -> None:
    res = CliRunner().invoke(main, ["filter", str(sim_log), "--end", "2s", "-o", "-"])
    assert res.exit_code == 0, res.stderr
    reader = make_reader(io.BytesIO(res.stdout_bytes), decoder_factories=[DecoderFactory()])
    assert sum(1 for _ in reader.iter_decoded_messages()) > 0
    assert "wrote -" in res.stderr
    res = run("replay", str(sim_log), "--format", "csv", "-o", "-")
    assert res.exit_code == 0 and res.stdout.startswith("effector,policy")
    res = run("info", str(sim_log), "--format", "json", "-o", "-")
    assert json.loads(res.stdout)["kind"] == "bbs"


#: arguments that make each command with a --format run (a new command must be added here)
FORMAT_ARGS: dict[str, list[str]] = {
    "info": ["{log}"],
    "doctor": ["{log}"],
    "cat": ["{log}", "--end", "1s"],
    "replay": ["{log}"],
    "report": ["{log}", "--no-shapley"],
    "policies": [],
    "resim": ["{log}"],
    "sweep": ["-o", "{tmp}/sweep", "--seeds", "0", "--duration", "2s", "--workers", "0",
              "--no-influence"],
    "import": [
        str(ROS2 / "twist_mux_bag"), "--twist-mux", str(ROS2 / "twist_mux.yaml"),
        "-o", "{tmp}/imported.mcap", "--force",
    ],
}
#: where a command writes a parquet table (resim's -o is the re-simulated log)
TABLE_FLAG = {"resim": "--table"}


def test_every_format_choice_of_every_command_works(sim_log: Path, tmp_path: Path) -> None:
    seen = set()
    for cmd, opt in all_options():
        if opt.name != "fmt":
            continue
        assert cmd in FORMAT_ARGS, f"bbs {cmd} has --format: add it to FORMAT_ARGS"
        assert isinstance(opt.type, click.Choice)
        for choice in opt.type.choices:
            args = [a.format(log=sim_log, tmp=tmp_path) for a in FORMAT_ARGS[cmd]]
            args += ["--format", str(choice)]
            table = tmp_path / f"{cmd}.parquet"
            if choice == "parquet" and cmd == "sweep":  # the sweep writes OUT/summary.parquet
                table = tmp_path / "sweep" / "summary.parquet"
            elif choice == "parquet":
                args += [TABLE_FLAG.get(cmd, "-o"), str(table)]
            res = run(cmd, *args)
            assert res.exit_code == 0, (cmd, choice, res.output)
            if choice == "parquet":
                assert pl.read_parquet(table).height > 0
            elif choice in ("json",):
                json.loads(res.stdout)
            elif choice == "jsonl":
                [json.loads(x) for x in res.stdout.splitlines()]
            seen.add(cmd)
    assert seen == set(FORMAT_ARGS)
