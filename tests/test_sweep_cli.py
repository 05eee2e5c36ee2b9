"""``bbs sweep``, ``bbs resim`` and ``bbs report`` over many logs, on the command line."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import sweep_support
from click.testing import CliRunner

from bbs_replay.cli import main
from bbs_replay.fleet.sweep import read_rows
from recorders.reader import load

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "logs" / "golden.mcap"
SYNTHETIC = GOLDEN.parent / "synthetic.mcap"


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("scenario") / "short.toml"
    path.write_text(sweep_support.short_scenario_text())
    return path


@pytest.fixture(scope="module")
def kept(tmp_path_factory: pytest.TempPathFactory, short: Path) -> Path:
    """A small sweep that keeps its logs."""
    out = tmp_path_factory.mktemp("kept")
    res = CliRunner().invoke(main, [
        "sweep", "--scenario", str(short), "--seeds", "0-2", "--policy", "weighted",
        "--duration", "20", "--keep-logs", "--workers", "0", "-o", str(out),
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    return out


def test_sweep_prints_the_summary_and_the_same_json_on_a_rerun(tmp_path: Path, short: Path) -> None:
    args = ["sweep", "--scenario", str(short), "--seeds", "0-1", "--policy", "weighted",
            "--policy", "priority_wta", "--set", "behaviors.cruise.speed_mps=1.5,2",
            "--duration", "10", "--workers", "1", "-o", str(tmp_path)]  # fmt: skip
    first = CliRunner().invoke(main, [*args, "--format", "json"])
    assert first.exit_code == 0, first.output
    rep = json.loads(first.stdout)
    assert rep["total"] == 8 and rep["ran"] == 8 and rep["skipped"] == 0
    assert [(r["policy"], r["setting"]) for r in rep["summary"]] == [
        ("weighted", "behaviors.cruise.speed_mps=1.5"),
        ("weighted", "behaviors.cruise.speed_mps=2"),
        ("priority_wta", "behaviors.cruise.speed_mps=1.5"),
        ("priority_wta", "behaviors.cruise.speed_mps=2"),
    ]  # fmt: skip
    again = CliRunner().invoke(main, [*args, "--format", "json"])
    rep2 = json.loads(again.stdout)
    assert rep2["ran"] == 0 and rep2["skipped"] == 8 and rep2["summary"] == rep["summary"]
    text = CliRunner().invoke(main, args)
    assert text.exit_code == 0 and "success" in text.stdout and "95% CI" in text.stdout
    assert all(len(line) <= 100 for line in text.stdout.splitlines()[2:])
    pq = CliRunner().invoke(main, [*args, "--format", "parquet"])
    assert pq.exit_code == 0 and (tmp_path / "summary.parquet").is_file()
    assert "already done" in pq.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "behaviors.avoid_obstacle.priority=10,20"], "did you mean"),
        (["--set", "behaviors.cruise.priority=500"], "above scenario.p_max"),
        (["--seeds", "7-3"], "runs backwards"),
        (["--seeds", "x"], "--seeds"),
        (["--policy", "nosuch"], "unknown policy 'nosuch'"),
        (["--workers", "-1"], "--workers"),
        (["--duration", "0"], "--duration"),
        (["--scenario", "nosuch"], "no scenario 'nosuch'"),
    ],
)
def test_sweep_mistakes_are_one_line_without_a_traceback(
    tmp_path: Path, args: list[str], message: str
) -> None:
    res = CliRunner().invoke(main, ["sweep", "-o", str(tmp_path / "s"), *args])
    assert res.exit_code != 0
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.output and not (tmp_path / "s").exists()


def test_an_unreachable_scheduler_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("distributed")
    from bbs_replay.fleet import execute

    monkeypatch.setattr(execute, "CONNECT_TIMEOUT_S", 0.5)
    res = CliRunner().invoke(
        main, ["sweep", "--scheduler", "tcp://127.0.0.1:1", "--seeds", "0", "-o", str(tmp_path)]
    )
    assert res.exit_code != 0 and "cannot reach a Dask scheduler" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_sweep_on_a_dask_cluster_from_the_command_line(tmp_path: Path, short: Path) -> None:
    distributed = pytest.importorskip("distributed")
    args = ["sweep", "--scenario", str(short), "--seeds", "0-3", "--duration", "10",
            "--format", "csv", "--no-influence"]  # fmt: skip
    local = CliRunner().invoke(main, [*args, "--workers", "0", "-o", str(tmp_path / "a")])
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        dask = CliRunner().invoke(
            main, [*args, "--scheduler", cluster.scheduler_address, "-o", str(tmp_path / "b")]
        )
    assert dask.exit_code == 0, dask.output
    assert dask.stdout == local.stdout and "Dask scheduler" in dask.stderr


def test_resim_under_the_live_policy_reproduces_the_live_mission(tmp_path: Path) -> None:
    out = tmp_path / "again.mcap"
    res = CliRunner().invoke(main, ["resim", str(GOLDEN), "-o", str(out), "--format", "json"])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    live, again = rep["rows"]
    assert rep["closed_loop"] and live["run"] == "live" and again["run"] == "resim"
    assert {k: v for k, v in live.items() if k != "run"} == {
        k: v for k, v in again.items() if k != "run"
    }
    assert load(out).outputs.equals(load(GOLDEN).outputs)


def test_resim_with_another_policy_and_a_what_if(tmp_path: Path) -> None:
    out = tmp_path / "new.mcap"
    res = CliRunner().invoke(main, [
        "resim", str(GOLDEN), "--policy", "priority_wta", "--set-priority", "track_buoy=55",
        "--add-latency", "wander=40ms", "--drop", "cruise", "-o", str(out),
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "resim: priority_wta" in res.stdout and "what-if: drop cruise" in res.stdout
    log = load(out)
    assert log.config.policy == "priority_wta"
    votes = log.votes
    assert set(votes.filter(votes["behavior"] == "track_buoy")["priority"]) == {55.0}
    assert votes.filter(votes["behavior"] == "cruise").height == 0
    wander = votes.filter(votes["behavior"] == "wander")
    assert set((wander["arrival_ns"] - wander["cast_ns"]).to_list()) == {40_000_000}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([str(SYNTHETIC)], "only simulated runs can be re-simulated"),
        ([str(GOLDEN), "--drop", "nosuch"], "no behavior 'nosuch'"),
        ([str(GOLDEN), "--policy", "nosuch"], "unknown policy"),
        ([str(GOLDEN), "--policy", "weighted", "--policy", "damn", "-o", "x.mcap"], "one --policy"),
        (["nosuch.mcap"], "nosuch.mcap"),
    ],
)
def test_resim_mistakes_are_one_line(args: list[str], message: str) -> None:
    res = CliRunner().invoke(main, ["resim", *args])
    assert res.exit_code != 0 and message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.output


def test_report_over_a_folder_gives_rows_per_log_and_the_fleet(kept: Path) -> None:
    res = CliRunner().invoke(main, ["report", str(kept), "--no-shapley", "--format", "json"])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    assert len(rep["logs"]) == 3 and rep["errors"] == []
    per_log = [r for r in rep["rows"] if (r["effector"], r["behavior"]) == ("speed", "cruise")]
    assert len(per_log) == 3
    fleet = next(r for r in rep["fleet"] if (r["effector"], r["behavior"]) == ("speed", "cruise"))
    shares = [r["weight_share"] for r in per_log]
    assert fleet["logs"] == 3
    assert fleet["weight_share_mean"] == pytest.approx(sum(shares) / 3, abs=1e-12)
    text = CliRunner().invoke(main, ["report", str(kept / "logs" / "*.mcap"), "--no-shapley"])
    assert text.exit_code == 0 and "fleet report over 3 logs" in text.stdout


def test_report_over_many_logs_reports_an_unreadable_one_and_goes_on(
    kept: Path, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    logs = sorted(str(p) for p in (kept / "logs").glob("*.mcap"))
    res = CliRunner().invoke(
        main, ["report", *logs, str(bad), "--no-shapley", "--format", "csv", "--fleet"]
    )
    assert res.exit_code == 0, res.output
    assert f"warning: {bad}" in res.stderr
    assert res.stdout.splitlines()[0].startswith("effector,behavior,policy,logs,presence_mean")


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_stop_signal_ends_a_sweep_keeping_its_finished_rows(
    tmp_path: Path, short: Path, sig: int, status: int
) -> None:
    bbs = str(Path(sys.executable).parent / "bbs")
    out = tmp_path / "sweep"
    cmd = [bbs, "sweep", "--scenario", str(short), "--seeds", "0-999", "--policy", "weighted",
           "--duration", "20", "--workers", "1", "--keep-logs", "-o", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # the one worker writes a run's log, returns its row, then starts the next run: once two
    # logs are there, at least the first row has been sent to the driver
    deadline = time.monotonic() + 120
    while len(list((out / "logs").glob("*.mcap"))) < 2:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no run finished in 120 s"
        time.sleep(0.05)
    time.sleep(0.2)
    proc.send_signal(sig)
    try:
        _, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == status, stderr
    assert "Traceback" not in stderr
    assert f"interrupted by {signal.Signals(sig).name}:" in stderr, stderr
    kept = read_rows(out).height
    assert 0 < kept < 1000, stderr
    assert f"{kept} of 1000 runs are in {out}" in stderr, stderr
