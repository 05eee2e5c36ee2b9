"""Every worked example in docs/policies.md holds as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bbs_replay import FuseContext, Mode, Vote
from bbs_replay.policies import get_policy

DOC = (Path(__file__).parents[1] / "docs" / "policies.md").read_text()
SECTION = DOC.split("### Worked examples", 1)[1].split("\n#", 1)[0]
ROWS = [
    [c.strip() for c in line.strip().strip("|").split("|")]
    for line in SECTION.splitlines()
    if line.startswith("| `") and line.count("|") == 5
]
T = 10**9


def _votes(cell: str) -> list[Vote]:
    shared = "(the first two from one behavior)" in cell
    cell = cell.split("(", 1)[0]
    out = []
    for k, item in enumerate(x.strip() for x in cell.replace("`", "").split(",")):
        m = re.match(r"(-?[\d.]+)@([\d.]+)(?: cast ([\d.]+) s ago)?", item)
        assert m, item
        age = float(m.group(3) or 0.0)
        arrival = T - round(age * T)
        b = "b0" if shared and k < 2 else f"b{k}"
        out.append(Vote(b, "e", float(m.group(1)), float(m.group(2)), 10 * T, arrival, arrival,
                        k))  # fmt: skip
    return sorted(out, key=lambda v: (v.behavior, v.arrival_ns, v.seq))


def test_the_doc_has_worked_examples_for_every_builtin() -> None:
    names = {r[0].strip("`") for r in ROWS}
    assert names >= {"weighted", "weighted_accumulate", "rate_normalized", "plain_mean",
                     "priority_wta", "weighted_median", "decay", "damn"}  # fmt: skip


@pytest.mark.parametrize("row", ROWS, ids=[f"{r[0]} {r[1]}" for r in ROWS])
def test_worked_example(row: list[str]) -> None:
    policy, votes, output, mode = row
    expected = float(re.findall(r"`([-\d.]+)`", output)[-1])
    got = get_policy(policy.strip("`")).run(_votes(votes), FuseContext(T, 100.0, "e"))
    assert got.mode is Mode[mode.strip("`")]
    assert got.value == pytest.approx(expected, abs=5e-5 if "." in output else 1e-12)
