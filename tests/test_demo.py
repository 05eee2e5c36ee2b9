"""``bbs demo``: the whole product on the built-in scenario, as a new user runs it."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from bbs_replay.cli import main
from recorders.reader import load


def test_demo_records_replays_resimulates_and_writes_the_files(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    res = CliRunner().invoke(main, ["demo", "--out", str(out)])
    assert res.exit_code == 0, res.output
    text = res.output
    assert (out / "run.mcap").stat().st_size > 0 and (out / "run.rrd").stat().st_size > 0
    assert "the live policy replayed bit for bit: yes" in text
    for policy in ("weighted", "consume_once", "plain_mean", "damn", "wta_incumbent"):
        assert policy in text
    assert "7/7 buoys, 0 collisions, docked: yes" in text
    assert "replay is open-loop" in text and f"rerun {out / 'run.rrd'}" in text
    wide = [line for line in text.splitlines() if len(line) > 100 and str(out) not in line]
    assert not wide, "output wider than 100 columns"
    log = load(out / "run.mcap")
    assert not log.recovered and log.mission is not None and log.mission["docked"]


def test_the_demo_says_when_its_first_run_compiles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from bbs_replay.cli.cmd_demo import _first_compile

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert isinstance(_first_compile(), bool)  # the package's own cache, whatever it holds
    assert _first_compile(tmp_path)  # an empty cache: the kernels are built
    (tmp_path / "kernels.weighted-242.py311.nbi").write_bytes(b"")
    assert not _first_compile(tmp_path)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not _first_compile(tmp_path / "empty")  # unknown: no claim
