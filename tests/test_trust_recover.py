"""``bbs recover LOG -o FIXED.mcap``: a whole file from a truncated or damaged one, message
bytes unchanged, its summary marked recovered; mcap's own reader opens the copy with its CRC
checks."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner
from mcap.reader import make_reader

from bbs_replay.cli import main
from recorders.reader import load

GOLDEN = Path(__file__).resolve().parents[1] / "fixtures" / "logs" / "golden.mcap"


def _strict_count(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages())


def test_a_truncated_log_recovers_to_a_whole_file(tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(GOLDEN.read_bytes()[:100_000])
    fixed = tmp_path / "fixed.mcap"
    result = CliRunner().invoke(main, ["recover", str(cut), "-o", str(fixed)])
    assert result.exit_code == 0, result.output
    assert "its summary is marked recovered" in result.output
    part, copy = load(cut), load(fixed)
    assert copy.recovered and "recovered by bbs recover" in copy.recovery_note
    assert copy.votes.equals(part.votes) and copy.outputs.equals(part.outputs)
    assert copy.events.equals(part.events)
    assert _strict_count(fixed) > 1000  # a whole file: mcap's reader with CRC checks opens it
    info = json.loads(CliRunner().invoke(main, ["info", str(fixed), "--format", "json"]).stdout)
    assert info["recovered"] and info["problems"] == {"recovered": 1}
    assert CliRunner().invoke(main, ["doctor", str(fixed)]).exit_code == 1


def test_a_damaged_log_recovers_all_that_holds(tmp_path: Path) -> None:
    data = GOLDEN.read_bytes()
    a, b = 50_000, 58_000  # a duplicated region ending inside a chunk
    dup = tmp_path / "dup.mcap"
    dup.write_bytes(data[:b] + data[a:b] + data[b:])
    fixed = tmp_path / "fixed.mcap"
    result = CliRunner().invoke(main, ["recover", str(dup), "-o", str(fixed)])
    assert result.exit_code == 0, result.output
    assert "skipped: " in result.stderr
    copy, orig = load(fixed), load(GOLDEN)
    assert copy.recovered and not copy.damage
    assert copy.votes.equals(orig.votes) and copy.outputs.equals(orig.outputs)
    assert all(copy.readings[k].equals(orig.readings[k]) for k in orig.readings)
    assert copy.config == orig.config and copy.mission == orig.mission


def test_recover_refuses_to_overwrite_its_input(tmp_path: Path) -> None:
    src = tmp_path / "a.mcap"
    src.write_bytes(GOLDEN.read_bytes())
    result = CliRunner().invoke(main, ["recover", str(src), "-o", str(src), "--force"])
    assert result.exit_code == 1 and "is LOG itself" in result.output
