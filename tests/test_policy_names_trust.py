"""Names in a log are data: a policy a log names is never imported (design §5, issue 15), and
the policy a user names is (with the current-directory rule of docs/policies.md)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import Fixed

from bbs_replay import Agent, Ballot, Effector, Idle, hz, millis
from bbs_replay.cli import main
from recorders.recorder import McapRecorder

EVIL = (
    "from pathlib import Path\n"
    "Path(__file__).with_name('IMPORTED').write_text('ran')\n"
    "def fuse(live, ctx):\n"
    "    return 0.0\n"
)


def _log_naming(policy_name: str, path: Path) -> Path:
    agent = Agent(policy="weighted")
    agent.add(
        Fixed("a", hz(10), [Ballot("out", 1.0, priority=1.0, lifetime_ns=millis(300))]),
        Fixed("b", hz(5), [Ballot("out", 3.0, priority=3.0, lifetime_ns=millis(300))]),
        Effector("out", hz(10), lo=-5.0, hi=5.0, idle=Idle.fixed(0.0)),
    )
    agent.policy_name = policy_name  # what the recorder writes as bbs.run.policy
    with McapRecorder(path) as rec:
        agent.run(2_000_000_000, seed=1, sinks=[rec])
    return path


def run(*args: str) -> tuple[int, str, str]:
    res = CliRunner().invoke(main, list(args))
    return res.exit_code, res.stdout, res.stderr


@pytest.fixture
def evil_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    (tmp_path / "evilmod.py").write_text(EVIL)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    sys.modules.pop("evilmod", None)


def test_replay_of_a_log_naming_a_module_does_not_import_it(evil_dir: Path) -> None:
    log = _log_naming("evilmod:fuse", evil_dir / "run.mcap")
    code, out, err = run("replay", str(log))
    assert code != 0
    assert "never imported" in err and "--trust-log-policy" in err
    assert "Traceback" not in out + err
    assert not (evil_dir / "IMPORTED").exists()


def test_report_under_another_policy_does_not_import_the_logs_module(evil_dir: Path) -> None:
    log = _log_naming("evilmod:fuse", evil_dir / "run.mcap")
    code, out, err = run("report", str(log), "--policy", "weighted", "--format", "json")
    assert code == 0, err
    doc = json.loads(out)
    assert not (evil_dir / "IMPORTED").exists()
    assert {r["policy"] for r in doc["rows"]} == {"weighted"}
    assert any("live policy is not analyzed" in n for n in doc["notes"])


def test_builtins_print_named_by_a_log_prints_nothing(evil_dir: Path) -> None:
    log = _log_naming("builtins:print", evil_dir / "run.mcap")
    code, out, err = run("replay", str(log), "--format", "json")
    assert code != 0 and out == ""
    assert "never imported" in err


def test_trust_log_policy_imports_it_when_the_user_says_so(evil_dir: Path) -> None:
    log = _log_naming("evilmod:fuse", evil_dir / "run.mcap")
    code, _out, err = run("replay", str(log), "--trust-log-policy", "--format", "json")
    assert code == 0, err
    assert (evil_dir / "IMPORTED").exists()


def test_a_user_named_module_is_found_in_the_current_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """docs/policies.md's own-policy example works as written, without PYTHONPATH."""
    (tmp_path / "mypolicies.py").write_text(
        "def loudest(live, ctx):\n"
        '    """the vote of largest magnitude wins"""\n'
        "    return max(live, key=lambda v: abs(v.value)).value if live else None\n"
    )
    _log_naming("weighted", tmp_path / "run.mcap")
    monkeypatch.chdir(tmp_path)
    assert str(tmp_path) not in sys.path
    try:
        code, out, err = run("replay", "run.mcap", "--policy", "mypolicies:loudest",
                             "--format", "json")  # fmt: skip
        assert code == 0, err
        assert {r["policy"] for r in json.loads(out)["rows"]} == {"mypolicies:loudest"}
        code, out, err = run("replay", "run.mcap", "--policy", "./mypolicies.py:loudest")
        assert code == 0, err
    finally:
        sys.modules.pop("mypolicies", None)


def test_a_user_module_raising_systemexit_is_one_clear_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "quitter.py").write_text("raise SystemExit(0)\n")
    log = _log_naming("weighted", tmp_path / "run.mcap")
    monkeypatch.chdir(tmp_path)
    code, _out, err = run("replay", str(log), "--policy", "quitter:fn")
    assert code != 0 and "cannot import module 'quitter'" in err


def test_a_log_naming_a_policy_with_parameters_replays_exactly_without_trust(
    tmp_path: Path,
) -> None:
    """``decay:tau=0.1s`` is a built-in with parameters, not a module: no trust needed."""
    agent = Agent(policy="decay:tau=100ms")
    agent.add(
        Fixed("a", hz(10), [Ballot("out", 1.0, priority=1.0, lifetime_ns=millis(300))]),
        Fixed("b", hz(3), [Ballot("out", 3.0, priority=3.0, lifetime_ns=millis(700))]),
        Effector("out", hz(10), lo=-5.0, hi=5.0, idle=Idle.fixed(0.0)),
    )
    path = tmp_path / "decay.mcap"
    with McapRecorder(path) as rec:
        agent.run(2_000_000_000, seed=1, sinks=[rec])
    code, out, err = run("replay", str(path), "--format", "json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["live_policy"] == "decay:tau=0.1s"  # recorded by its canonical name
    rows = doc["rows"]
    assert [r["policy"] for r in rows] == ["decay:tau=0.1s"]
    assert rows[0]["frac_changed"] == 0.0 and rows[0]["ticks"] == 20
