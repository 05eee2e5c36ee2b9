"""The README's tour runs as written, and its set-up commands are the ones CI uses."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README, flags=re.S)


def test_the_readme_tour_is_examples_tour_and_runs_as_written(tmp_path: Path) -> None:
    blocks = python_blocks()
    assert blocks, "README has no python block"
    assert blocks[0] == (ROOT / "examples" / "tour.py").read_text()
    script = tmp_path / "tour.py"
    script.write_text(blocks[0])
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, check=False, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert "OVERRIDE, winner brake" in done.stdout


def test_ci_runs_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text()
    shell = re.findall(r"```sh\n(.*?)```", README, flags=re.S)
    test_cmd = next(s for s in shell if "pytest" in s)
    assert ".venv/bin/python -m pytest" in test_cmd
    assert ".venv/bin/python -m pytest" in ci
    assert '-e ".[test]"' in test_cmd and '-e ".[test]"' in ci


def test_the_readme_command_tour_runs_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every `bbs ...` line of the command-line tour, in order, in a fresh directory."""
    import shlex

    from click.testing import CliRunner

    from bbs_replay.cli import main

    tour = README.split("## Tour of the command line", 1)[1]
    block = re.search(r"```sh\n(.*?)```", tour, flags=re.S)
    assert block is not None
    lines = [ln.split("#", 1)[0].strip() for ln in block.group(1).splitlines()]
    commands = [shlex.split(ln)[1:] for ln in lines if ln.startswith("bbs ")]
    assert len(commands) >= 6
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    for args in commands:
        res = runner.invoke(main, args)
        assert res.exit_code == 0, (args, res.output, res.stderr)
    assert (tmp_path / "run.mcap").exists() and (tmp_path / "run.rrd").exists()
    assert (tmp_path / "ticks.parquet").exists()


def test_the_readme_real_time_lines_record_the_tour_agent(tmp_path: Path) -> None:
    """The two lines of "Your own robot, in real time", after the tour (1 s instead of 10)."""
    blocks = python_blocks()
    rt = next(b for b in blocks if "record_realtime" in b)
    assert len(rt.strip().splitlines()) == 2 and "seconds(10)" in rt
    script = tmp_path / "rt.py"
    script.write_text(blocks[0] + rt.replace("seconds(10)", "seconds(1)") + textwrap.dedent(
        """
        from recorders.reader import load
        log = load("robot.mcap")
        assert not log.recovered and log.config.clock == "wall" and log.outputs.height >= 5
        print("ok")
        """
    ))  # fmt: skip
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, check=False, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().endswith("ok")
