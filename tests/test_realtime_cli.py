"""``bbs run`` and ``bbs record --realtime``, and stopping any recording command by a signal:
the log is whole (no recovery note), ``interrupted`` is true, the exit status is the
signal's, and the log replays bit-exact under its own policy."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from bbs_replay.cli import main
from bbs_replay.replay import compare, replay_log
from recorders.reader import load

BBS = str(Path(sys.executable).parent / "bbs")

BOT = textwrap.dedent(
    """
    from bbs_replay import Agent, Ballot, Behavior, Effector, Idle, Sensor, hz, millis


    class Ticker(Sensor):
        fields = {"n": "int64"}

        def setup(self):
            self.n = 0

        def sample(self, t_ns):
            self.n += 1
            return {"n": self.n}


    class Cruise(Behavior):
        def step(self, t_ns, readings):
            r = readings["ticker"]
            n = r.data["n"] if r is not None else 0
            return [Ballot("speed", 1.0 + (n % 5) / 10, 1.0 + n % 3, millis(150))]


    class Brake(Behavior):
        def step(self, t_ns, readings):
            return [Ballot("speed", 0.0, 100.0, millis(30))]


    def make_agent():
        return Agent().add(
            Ticker("ticker", hz(40)),
            Cruise("cruise", hz(20), sensors=["ticker"]),
            Brake("brake", hz(3)),
            Effector("speed", hz(25), lo=0.0, hi=2.0, idle=Idle.fixed(0.0)),
        )


    def not_an_agent():
        return 42
    """
)


def invoke(*args: str) -> Any:
    return CliRunner().invoke(main, list(args))


def assert_whole_interrupted_and_exact(path: Path) -> None:
    log = load(path)
    assert not log.recovered and log.recovery_note == ""
    info = json.loads(invoke("info", str(path), "--format", "json").output)
    assert info["whole"] and not info["recovered"] and info["interrupted"] is True
    assert "; whole" in invoke("info", str(path)).output.splitlines()[0]
    assert log.outputs.height > 0
    for eff, rep in replay_log(log, log.config.policy).items():
        res = compare(log.outputs.filter(effector=eff), rep)
        assert res["frac_changed"] == 0.0, res


def start_and_signal(
    cmd: list[str], cwd: Path, out: Path, sig: int
) -> subprocess.CompletedProcess[str]:
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not (out.exists() and out.stat().st_size > 0):  # started: the handlers are in
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    return subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_bbs_run_stopped_by_a_signal_leaves_a_whole_log(
    tmp_path: Path, sig: int, status: int
) -> None:
    (tmp_path / "mybot.py").write_text(BOT)
    out = tmp_path / "run.mcap"
    res = start_and_signal([BBS, "run", "mybot:make_agent", "-o", "run.mcap"], tmp_path, out, sig)
    assert res.returncode == status, res.stderr
    assert f"({signal.Signals(sig).name})" in res.stderr and "is finished" in res.stderr
    assert "Traceback" not in res.stderr
    assert_whole_interrupted_and_exact(out)


def test_bbs_record_realtime_stopped_by_sigterm_leaves_a_whole_log(tmp_path: Path) -> None:
    out = tmp_path / "rt.mcap"
    cmd = [BBS, "record", "--realtime", "-o", str(out), "--scenario", "harder"]
    res = start_and_signal(cmd, tmp_path, out, signal.SIGTERM)
    assert res.returncode == 143, res.stderr
    assert_whole_interrupted_and_exact(out)
    log = load(out)
    assert log.config.clock == "wall" and log.boat is not None and log.boat.height > 0


def test_bbs_run_with_a_duration_records_and_ends_by_itself(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "mybot.py").write_text(BOT)
    monkeypatch.chdir(tmp_path)
    res = invoke("run", "mybot:make_agent", "-o", "run.mcap", "--duration", "1")
    assert res.exit_code == 0, res.output
    assert "deadline misses" in res.output and "records dropped" in res.output
    log = load(tmp_path / "run.mcap")
    assert not log.recovered and log.config.clock == "wall"
    assert json.loads(invoke("info", "run.mcap", "--format", "json").output)["interrupted"] is False


def test_bbs_replay_of_a_wall_clock_log_gives_times_from_the_logs_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "mybot.py").write_text(BOT)
    monkeypatch.chdir(tmp_path)
    assert invoke("run", "mybot:make_agent", "-o", "run.mcap", "--duration", "1").exit_code == 0
    res = invoke("replay", "run.mcap", "--policy", "plain_mean", "--start", "0.2")
    assert res.exit_code == 0, res.output
    assert "window: [0.2 s, end) from the log's start" in res.output, res.output
    row = next(line for line in res.output.splitlines() if line.startswith("speed"))
    diverges = float(row.split()[7])  # effector policy ticks max mean rms changed diverges
    assert 0.2 <= diverges <= 2.0, row  # not a Unix time


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("mybot", "MODULE:FUNCTION"),
        ("nosuchbot:make", "cannot import module 'nosuchbot'"),
        ("mybot:missing", "has no 'missing'"),
        ("mybot:not_an_agent", "must return an Agent"),
    ],
)
def test_bbs_run_refuses_a_bad_factory_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, spec: str, words: str
) -> None:
    (tmp_path / "mybot.py").write_text(BOT)
    monkeypatch.chdir(tmp_path)
    res = invoke("run", spec, "-o", "x.mcap", "--duration", "1")
    assert res.exit_code != 0
    assert len(res.stderr.strip().splitlines()) == 1 and words in res.stderr, res.stderr
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_a_simulated_recording_stopped_by_a_signal_is_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sig: int, status: int
) -> None:
    import bbs_replay.sim as sim

    real_build = sim.build

    def build(*a: Any, **kw: Any) -> Any:
        setup = real_build(*a, **kw)
        step, n = setup.world.step, {"i": 0}

        def signalling_step(t_ns: int, dt_ns: int) -> None:
            n["i"] += 1
            if n["i"] == 1500:
                os.kill(os.getpid(), sig)  # as a supervisor would, mid-run
            step(t_ns, dt_ns)

        setup.world.step = signalling_step
        return setup

    monkeypatch.setattr(sim, "build", build)
    out = tmp_path / "sig.mcap"
    res = invoke("record", "-o", str(out))
    assert res.exit_code == status, res.output
    assert "interrupted at t=14.99 s" in res.stderr
    assert_whole_interrupted_and_exact(out)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers restored


def test_the_demo_stopped_while_recording_leaves_a_whole_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import bbs_replay.sim as sim

    real_build = sim.build

    def build(*a: Any, **kw: Any) -> Any:
        setup = real_build(*a, **kw)
        step = setup.world.step

        def signalling_step(t_ns: int, dt_ns: int) -> None:
            if t_ns == 5_000_000_000:
                os.kill(os.getpid(), signal.SIGTERM)
            step(t_ns, dt_ns)

        setup.world.step = signalling_step
        return setup

    monkeypatch.setattr(sim, "build", build)
    res = invoke("demo", "--out", str(tmp_path / "demo"))
    assert res.exit_code == 143, res.output
    assert_whole_interrupted_and_exact(tmp_path / "demo" / "run.mcap")
