"""A fuzz test: seeded mutations and truncations of the fixtures (byte changes, random runs,
cuts, duplicated, deleted and zeroed regions). No traceback, no hang, and no mutation that
changes the data read goes unreported. ``python scripts/fuzz_logs.py`` runs thousands."""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzzing import fuzz

FIXTURES = sorted((Path(__file__).resolve().parents[1] / "fixtures" / "logs").glob("*.mcap"))


@pytest.mark.parametrize("source", FIXTURES, ids=lambda p: p.name)
def test_mutated_fixtures_never_go_wrong_silently(source: Path, tmp_path: Path) -> None:
    out = fuzz(source, tmp_path, cases=120, seed=15, info_every=4)
    assert out.cases == 120
    assert not out.tracebacks, out.tracebacks[:3]
    assert not out.hangs, out.hangs[:3]
    assert not out.silent, out.silent[:3]
    assert out.refused + out.reported + out.unchanged == out.cases
