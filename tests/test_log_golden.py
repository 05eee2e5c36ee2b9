"""The golden log in fixtures/logs/ (regenerate: python fixtures/logs/regenerate.py)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from click.testing import CliRunner

from bbs_replay.cli import main
from recorders.reader import load

LOGS = Path(__file__).resolve().parents[1] / "fixtures" / "logs"


def _expected_of(path: Path) -> dict[str, object]:
    spec = importlib.util.spec_from_file_location("regenerate", LOGS / "regenerate.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.expected(path)  # type: ignore[no-any-return]


def test_golden_log_reads_as_recorded() -> None:
    path = LOGS / "golden.mcap"
    assert path.stat().st_size < 300_000
    want = json.loads((LOGS / "golden.json").read_text())
    got = json.loads(json.dumps(_expected_of(path)))
    assert got == want
    assert want["votes"] > 200 and want["outputs"] > 500 and want["boat"] > 100


def test_golden_log_bulk_and_generic_agree_and_info_reads_it() -> None:
    path = LOGS / "golden.mcap"
    a, b = load(path), load(path, bulk=False)
    assert a.votes.equals(b.votes) and a.outputs.equals(b.outputs)
    assert a.geometry is not None and len(a.geometry["buoys"]) == 7
    result = CliRunner().invoke(main, ["info", str(path), "--format", "json"])
    assert result.exit_code == 0
    info = json.loads(result.output)
    assert info["counts"]["votes"] == a.votes.height
    assert info["mission"]["buoys_total"] == 7
