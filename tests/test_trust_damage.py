"""Every byte checked: a damaged chunk is skipped and named (which one, its topics, time span
and message count) and the rest of the file is still read; damage in the middle loses only
the damaged part; a cut summary is a recovered file; ``bbs info`` says DAMAGED, replay and
report warn, ``bbs doctor`` exits 1 (docs/log-format.md, "Integrity")."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import polars as pl
import pytest
from click.testing import CliRunner
from test_trust_contract import good_votes, write_log

from bbs_replay.cli import main
from recorders.mcapscan import scan
from recorders.reader import load

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "logs"
GOLDEN = FIXTURES / "golden.mcap"


def chunks(path: Path) -> list[tuple[int, int, int]]:
    """(offset, length, records offset) of each chunk."""
    s = scan(path)
    try:
        assert not s.damage
        return [(c.offset, c.length, c.records_offset) for c in s.chunks]
    finally:
        s.close()


def flip(data: bytes, at: int) -> bytes:
    d = bytearray(data)
    d[at] ^= 0x5A
    return bytes(d)


def test_a_clean_file_is_verified_by_its_data_section_crc() -> None:
    s = scan(GOLDEN)
    assert s.verified and not s.damage and not s.truncated
    s.close()


def test_a_damaged_chunk_in_the_middle_is_skipped_and_named(tmp_path: Path) -> None:
    data = GOLDEN.read_bytes()
    off, length, rec = chunks(GOLDEN)[2]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(flip(data, rec + (off + length - rec) // 2))
    log, orig = load(bad), load(GOLDEN)
    assert not log.recovered
    (note,) = [x for x in log.damage if x.startswith("chunk ")]
    assert note.startswith(f"chunk 2 at byte {off} is damaged")
    assert "messages of /bbs/" in note and "from log time" in note
    assert any(x.startswith("the data section's CRC does not match") for x in log.damage)
    checks = {p.check for p in log.problems}
    assert "data_crc" in checks and {"chunk_crc", "chunk_damaged"} & checks
    # everything outside the damaged chunk is read: the votes lost are within its time span
    lost = orig.votes.join(log.votes, on="seq", how="anti")
    assert 0 < lost.height < orig.votes.height // 2
    kept = orig.votes.join(lost, on="seq", how="anti")
    assert log.votes.equals(kept)
    assert log.outputs.height < orig.outputs.height and log.outputs.height > 0


def test_a_chunk_crc_catches_damage_in_a_file_without_a_data_section_crc(tmp_path: Path) -> None:
    votes = [v | {"seq": i, "arrival_ns": i * 10**8, "cast_ns": i * 10**8}
             for i, v in enumerate(good_votes() * 50)]  # fmt: skip
    path = write_log(tmp_path / "foreign.mcap", votes=votes, outputs=[])  # mcap's own Writer
    s = scan(path)
    assert not s.verified  # no data-section CRC: each chunk is checked on its own
    ((off, _length, rec),) = [(c.offset, c.length, c.records_offset) for c in s.chunks]
    s.close()
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(flip(path.read_bytes(), rec + 40))
    log = load(bad)
    assert log.votes.height == 0 and len(log.damage) == 1
    assert f"chunk 0 at byte {off} is damaged" in log.damage[0]
    assert "1000 messages of /bbs/votes/speed/cruise" in log.damage[0]


def test_a_duplicated_region_loses_nothing_and_is_reported(tmp_path: Path) -> None:
    data = GOLDEN.read_bytes()
    off, length, _ = chunks(GOLDEN)[2]
    a, b = off - 3000, off + length // 3  # a region ending inside chunk 2, copied after itself
    dup = tmp_path / "dup.mcap"
    dup.write_bytes(data[:b] + data[a:b] + data[b:])
    log, orig = load(dup), load(GOLDEN)
    assert not log.recovered and log.damage
    assert log.votes.equals(orig.votes) and log.outputs.equals(orig.outputs)
    assert log.events.equals(orig.events)
    info = json.loads(CliRunner().invoke(main, ["info", str(dup), "--format", "json"]).stdout)
    assert not info["recovered"] and not info["whole"] and info["damage"]


def test_mid_file_garbage_loses_only_the_damaged_part(tmp_path: Path) -> None:
    data = GOLDEN.read_bytes()
    c = chunks(GOLDEN)
    off, _length, _ = c[1]
    d = bytearray(data)
    d[off : off + 12] = b"\xff" * 12  # chunk 1's record header is gone
    bad = tmp_path / "garbage.mcap"
    bad.write_bytes(bytes(d))
    log, orig = load(bad), load(GOLDEN)
    assert not log.recovered
    assert any("are no record: skipped" in x for x in log.damage)
    start, end = c[2][0], c[-1][0]  # chunks after the damage are all read
    assert log.votes.height > orig.votes.height // 2
    assert int(log.votes["arrival_ns"].max()) == int(orig.votes["arrival_ns"].max())  # type: ignore[arg-type]
    assert start < end


def test_a_cut_summary_is_a_recovered_file(tmp_path: Path) -> None:
    data = GOLDEN.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: summary_start + 50])
    log = load(cut)
    assert log.recovered and "ends in its summary section" in log.recovery_note
    assert log.votes.equals(load(GOLDEN).votes)
    result = CliRunner().invoke(main, ["info", str(cut)])
    assert "RECOVERED" in result.output


@pytest.mark.parametrize("command", ["info", "replay", "report", "doctor"])
def test_commands_say_a_file_is_damaged(tmp_path: Path, command: str) -> None:
    data = GOLDEN.read_bytes()
    off, _length, rec = chunks(GOLDEN)[3]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(flip(data, rec + 100))
    args = [command, str(bad)] + (["--no-shapley"] if command == "report" else [])
    result = CliRunner().invoke(main, args)
    assert result.exit_code == (1 if command == "doctor" else 0), result.output
    text = result.output
    if command == "info":
        assert "DAMAGED" in text and f"chunk 3 at byte {off} is damaged" in text
    else:
        assert f"chunk 3 at byte {off} is damaged" in text


def test_the_issue_examples_are_reported(tmp_path: Path) -> None:
    """The two mutants of the issue, by where they fall today: a byte in a chunk of
    ``synthetic.mcap`` and one in a chunk of ``golden.mcap``."""
    for name in ("synthetic.mcap", "golden.mcap"):
        data = (FIXTURES / name).read_bytes()
        _off, length, rec = chunks(FIXTURES / name)[-1]
        bad = tmp_path / name
        bad.write_bytes(flip(data, rec + length // 3))
        log = load(bad)
        assert log.damage and log.problems, name
        assert isinstance(log.votes, pl.DataFrame)
