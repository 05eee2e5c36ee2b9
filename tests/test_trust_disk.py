"""A full disk is one line naming the file and the cause, in every command that writes, and
``bbs record`` keeps what it had completed. ``/dev/full`` (behind a symlink with the file name
a command wants) fails every write with ENOSPC, as a full disk does."""

from __future__ import annotations

import errno
import io
from pathlib import Path

import pytest
import synthetic_agent as synthetic
from click.testing import CliRunner

from bbs_replay import seconds
from bbs_replay.cli import main
from bbs_replay.errors import WriteError
from recorders.reader import load
from recorders.recorder import McapRecorder

ROOT = Path(__file__).resolve().parents[1]
LOG = str(ROOT / "fixtures" / "logs" / "golden.mcap")
FULL = Path("/dev/full")


class FillingDisk(io.RawIOBase):
    """A file on a disk that fills up after ``room`` bytes."""

    def __init__(self, room: int) -> None:
        self.room, self.data, self.name = room, bytearray(), "disk.mcap"

    def writable(self) -> bool:
        return True

    def write(self, b: object) -> int:
        data = bytes(b)  # type: ignore[call-overload]
        if len(self.data) + len(data) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.data += data
        return len(data)


def test_a_full_disk_stops_the_recorder_with_the_file_and_keeps_the_complete_chunks(
    tmp_path: Path,
) -> None:
    disk = FillingDisk(60_000)
    rec = McapRecorder(disk, chunk_size=8192)  # type: ignore[arg-type]
    with pytest.raises(WriteError, match=r"disk.mcap: cannot write: No space left on device"):
        synthetic.agent(4).run(seconds(60), seed=4, sinks=[rec])
    kept = tmp_path / "kept.mcap"
    kept.write_bytes(bytes(disk.data))
    log = load(kept)  # what was written before the disk filled up is read back
    assert log.recovered and log.votes.height > 100


needs_dev_full = pytest.mark.skipif(not FULL.exists(), reason="no /dev/full here")


@needs_dev_full
@pytest.mark.parametrize(
    ("name", "args"),
    [
        ("run.mcap", ["record", "--duration", "5", "--force", "-o"]),
        ("info.json", ["info", LOG, "--format", "json", "-o"]),
        ("s.csv", ["replay", LOG, "--series"]),
        ("s.parquet", ["replay", LOG, "--series"]),
        ("r.csv", ["replay", LOG, "--format", "csv", "-o"]),
        ("r.txt", ["report", LOG, "--no-shapley", "-o"]),
        ("r.json", ["report", LOG, "--no-shapley", "--format", "json", "-o"]),
        ("r.rrd", ["view", LOG, "-o"]),
        ("d.txt", ["doctor", LOG, "-o"]),
    ],
    ids=["record", "info", "series-csv", "series-parquet", "replay-csv", "report", "report-json",
         "view", "doctor"],
)  # fmt: skip
def test_every_command_that_writes_says_which_file_is_full(
    tmp_path: Path, name: str, args: list[str]
) -> None:
    target = tmp_path / name
    target.symlink_to(FULL)
    result = CliRunner().invoke(main, [*args, str(target)])
    assert result.exit_code == 1, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    line = result.output.strip().splitlines()[-1]
    assert line.startswith(f"Error: {target}: cannot write: ") and "No space left" in line


@needs_dev_full
def test_a_full_standard_output_is_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    with open(FULL, "w") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "bbs_replay._entry", "info", LOG], stdout=full,
            stderr=subprocess.PIPE, text=True, check=False,
        )  # fmt: skip
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert "standard output: cannot write: No space left on device" in proc.stderr
