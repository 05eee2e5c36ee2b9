"""Each policy owns its attribution: a user policy's own attribution is what `bbs report`
uses; one without gets the generic one and the report says so (issue 10)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from conftest import Fixed

from analyzers.influence import by_behavior
from analyzers.report import build_report
from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, hz, millis
from bbs_replay.policies import GENERIC, available
from bbs_replay.runlog import from_memory

PICKER = '''
from bbs_replay import Attribution, Fusion, Mode, Policy

def pick_low(live, ctx):
    """the lowest value wins"""
    if not live:
        return None
    return min(live, key=lambda v: v.value).value

def lowest_only(live, ctx, fusion):
    low = min(v.value for v in live)
    return [1.0 if v.value == low else 0.0 for v in live]

picker = Policy("picker", pick_low, "the lowest value wins",
                attribution=Attribution("lowest", "the lowest vote", lowest_only))
'''


def _log():
    agent = Agent(policy="weighted")
    agent.add(
        Fixed("a", hz(10), [Ballot("out", 1.0, priority=1.0, lifetime_ns=millis(300))]),
        Fixed("b", hz(10), [Ballot("out", 3.0, priority=3.0, lifetime_ns=millis(300))]),
        Effector("out", hz(10), lo=-5.0, hi=5.0, idle=Idle.fixed(0.0)),
    )
    sink = MemorySink()
    agent.run(2_000_000_000, seed=1, sinks=[sink])
    return from_memory(sink)


@pytest.fixture
def picker_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    (tmp_path / "pickmod.py").write_text(PICKER)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "pickmod"
    sys.modules.pop("pickmod", None)


def test_a_user_policy_with_its_own_attribution_gets_it(picker_module: str) -> None:
    rep = build_report(_log(), policies=[f"{picker_module}:picker"], shapley=False,
                       with_seed_claim=False)  # fmt: skip
    rows = [r for r in rep["rows"] if r["policy"] == "picker"]
    share = by_behavior(rows, "weight_share")
    # a votes 1, b votes 3, both from t=0 (behaviors run before effectors at equal times):
    # the lowest (a) produced the output at every tick
    assert share[("out", "a")] == 1.0 and share[("out", "b")] == 0.0
    assert not any("declares no attribution" in n for n in rep["notes"])


def test_a_bare_function_gets_the_generic_attribution_and_the_report_says_so(
    picker_module: str,
) -> None:
    """A user policy that picks one behavior's vote gives that behavior 1 (issue 11), even
    without declaring an attribution; the report says the generic one was used."""
    rep = build_report(_log(), policies=[f"{picker_module}:pick_low"], shapley=False,
                       with_seed_claim=False)  # fmt: skip
    rows = [r for r in rep["rows"] if r["policy"] == f"{picker_module}:pick_low"]
    share = by_behavior(rows, "weight_share")
    # the generic attribution: the vote whose value is the output
    assert share[("out", "a")] == 1.0 and share[("out", "b")] == 0.0
    assert any(f"'{picker_module}:pick_low' declares no attribution" in n for n in rep["notes"])


def test_a_bare_mean_gets_priority_weights_from_the_generic_attribution(
    picker_module: str, tmp_path: Path
) -> None:
    (tmp_path / "meanmod.py").write_text(
        "def mean(live, ctx):\n"
        "    return sum(v.value for v in live) / len(live) if live else None\n"
    )
    try:
        rep = build_report(_log(), policies=["meanmod:mean"], shapley=False,
                           with_seed_claim=False)  # fmt: skip
    finally:
        sys.modules.pop("meanmod", None)
    share = by_behavior([r for r in rep["rows"] if r["policy"] == "meanmod:mean"], "weight_share")
    assert share[("out", "b")] == pytest.approx(3 * share[("out", "a")])


@pytest.mark.parametrize("pol", available(), ids=lambda p: p.name)
def test_every_builtin_declares_its_attribution(pol) -> None:
    assert pol.attribution is not None and pol.attributes is not GENERIC
