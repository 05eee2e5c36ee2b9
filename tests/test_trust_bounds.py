"""Bounded inputs: every scenario number and command-line number is checked against its
documented bound (docs/simulation.md, docs/log-format.md) and refused with one clear line;
and the smaller trust items (a BOM, a FIFO, control characters, Ctrl-C at start-up)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from bbs_replay.cli import main
from bbs_replay.cli.output import printable
from bbs_replay.errors import ConfigError
from bbs_replay.sim import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = (ROOT / "bbs_replay" / "sim" / "scenarios" / "default.toml").read_text()
LOG = ROOT / "fixtures" / "logs" / "synthetic.mcap"


def _with(table: str, line: str) -> str:
    """The default scenario with ``line`` (``key = value``) set in ``[table]``."""
    key = line.split("=")[0].strip()
    out, section, done = [], None, False
    for raw in DEFAULT.splitlines():
        m = re.match(r"\[(.*)\]$", raw.strip())
        if m:
            if section == table and not done:
                out.append(line)
                done = True
            section = m.group(1)
        if section == table and re.match(rf"{key}\s*=", raw.strip()):
            raw, done = line, True
        out.append(raw)
    if not done:
        out += [f"[{table}]", line]
    return "\n".join(out) + "\n"


@pytest.mark.parametrize(
    ("table", "line", "word"),
    [
        ("sensors.sonar", "beams = 1000000000", "sensors.sonar.beams: must be <= 1000"),
        ("behaviors.cruise", "lifetime_s = 1e20", "behaviors.cruise.lifetime_s: must be <= 3600"),
        ("behaviors.cruise", "phase_ms = 1e308", "behaviors.cruise.phase_ms: must be <= 3.6e+06"),
        ("scenario", "duration_s = 1e300", "scenario.duration_s: must be <= 86400"),
        ("sensors.camera", "rate_hz = 1e-300", "sensors.camera.rate_hz: must be >= 0.001"),
        ("scenario", "seed = 100000000000000000000", "scenario.seed: must be <="),
        ("boat", "radius_m = 1e7", "boat.radius_m: must be within +-1e+06"),
        ("scenario", "duration_s = 86000", "about 1.27e+07 messages"),
        ("behaviors.cruise", "latency_ms = 1e9", "behaviors.cruise.latency_ms: must be <= 60000"),
    ],
    ids=["beams", "lifetime", "phase", "duration", "rate", "seed", "generic-cap", "budget",
         "latency"],
)  # fmt: skip
def test_scenario_numbers_out_of_bounds_are_one_line(table: str, line: str, word: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_scenario(_with(table, line), source="s.toml")
    msg = str(info.value)
    assert msg.startswith("s.toml: ") and word in msg and "\n" not in msg


def test_too_many_buoys_are_refused() -> None:
    text = DEFAULT + "".join("[[world.buoys]]\nx = 50\ny = 10\n" for _ in range(1001))
    with pytest.raises(ConfigError, match=r"world.buoys: 100\d entries, at most 1000"):
        parse_scenario(text, source="s.toml")


def test_a_scenario_file_with_a_bom_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + DEFAULT.encode())
    assert load_scenario(str(path)).config == load_scenario("default").config
    assert parse_scenario("\ufeff" + DEFAULT).config == load_scenario("default").config


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_not_called_empty(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    for args in (["info", str(fifo)], ["record", "-o", str(tmp_path / "x.mcap"),
                                        "--scenario", str(fifo)]):  # fmt: skip
        result = CliRunner().invoke(main, args)
        assert result.exit_code == 1, result.output
        assert "not a regular file" in result.output and "empty" not in result.output


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["replay", str(LOG), "--scale-lifetime", "1e18"], "--scale-lifetime *=1e+18: factor"),
        (["replay", str(LOG), "--add-latency", "1e30s"], "--add-latency: '1e30s' is too long"),
        (["replay", str(LOG), "--add-latency", "2days"], "is not a duration"),
        (["replay", str(LOG), "--add-latency", "100000s"], "latency must be in [0, 1 day]"),
        (["replay", str(LOG), "--scale-priority", "x=1e400"], "is not finite"),
        (["replay", str(LOG), "--p-max", "inf"], "--p-max: must be a finite number"),
        (["report", str(LOG), "--start", "1e30"], "'1e30' is too long"),
        (["record", "-o", "x.mcap", "--duration", "1e300"], "'1e300' is not finite"),
        (["record", "-o", "x.mcap", "--duration", "100000"], "--duration: must be in (0, 86400]"),
        (["record", "-o", "x.mcap", "--duration", "80000"], "--duration: 80000 s at these rates"),
        (["record", "-o", "x.mcap", "--seed", str(10**20)], "is not in the range"),
    ],
    ids=["scale-lifetime", "add-latency-1e30", "bad-unit", "add-latency-day", "scale-priority",
         "p-max", "start", "duration-inf", "duration", "budget", "seed"],
)  # fmt: skip
def test_command_line_numbers_out_of_bounds_are_one_line(
    tmp_path: Path, args: list[str], word: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(main, args)
    assert result.exit_code != 0
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert word in result.output, result.output
    assert "Traceback" not in result.output


def test_error_messages_never_echo_raw_control_characters(tmp_path: Path) -> None:
    assert printable("a\rb\x1b[2Jc\u202ed\n") == "a\\rb\\x1b[2Jc\\u202ed\\n"
    path = tmp_path / "s.toml"
    path.write_text(_with("scenario", 'name = "evil\\r\\u001b[2Jname"'))
    result = CliRunner().invoke(main, ["record", "-o", str(tmp_path / "x.mcap"),
                                       "--scenario", str(path)])  # fmt: skip
    assert result.exit_code == 1
    assert "\r" not in result.output and "\x1b" not in result.output
    assert "evil\\rname" in result.output or "evil\\r\\x1b[2Jname" in result.output


def test_ctrl_c_during_start_up_is_one_line(tmp_path: Path) -> None:
    bbs = Path(sys.executable).parent / "bbs"
    if not bbs.exists():
        pytest.skip("no bbs script in this environment")
    # Python reports each import as it ends (-X importtime): the signal goes once the entry
    # point is imported, while the command line's slow imports (numpy, polars) run, and not
    # before (a Ctrl-C during the interpreter's own start-up is not the entry point's to
    # catch; a fixed delay reached it there on a loaded machine)
    env = os.environ | {"PYTHONPROFILEIMPORTTIME": "1"}
    proc = subprocess.Popen([str(bbs), "info", str(LOG)], stderr=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=env)  # fmt: skip
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.rstrip().endswith("bbs_replay._entry"):
            break
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=30)
    err = "".join(seen) + err
    assert "bbs_replay._entry" in err, err
    assert "Traceback" not in err
    assert proc.returncode in (130, 0), err  # 0: the command was fast enough to finish
    if proc.returncode == 130:
        assert "bbs: interrupted" in err
