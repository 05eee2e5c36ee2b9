"""`bbs policies --check`: the fusion laws a user runs on their own policy."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from bbs_replay.cli import main
from bbs_replay.policies import available, get_policy
from bbs_replay.policies.check import CORE_LAWS, check_policy

BAD = '''
import random
_calls = [0]

def drifting(live, ctx):
    """not deterministic and not bounded"""
    _calls[0] += 1
    return 1000.0 + _calls[0]

def never_idle(live, ctx):
    """answers 0 with nothing live"""
    return 0.0 if not live else live[0].value
'''


@pytest.fixture
def bad_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    (tmp_path / "badpol.py").write_text(BAD)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "badpol"
    sys.modules.pop("badpol", None)


@pytest.mark.parametrize("pol", available(), ids=lambda p: p.name)
def test_every_builtin_obeys_the_laws_of_any_fusion(pol) -> None:
    results = {r.law: r for r in check_policy(pol, cases=300)}
    assert all(results[law].holds for law in CORE_LAWS), results


def test_the_seed_family_obeys_the_seeds_rules_too() -> None:
    for name in ("weighted", "weighted_median", "decay", "rate_normalized", "damn"):
        assert all(r.holds for r in check_policy(get_policy(name), cases=300)), name


def test_a_broken_policy_is_reported_with_its_first_counterexample(bad_module: str) -> None:
    res = {r.law: r for r in check_policy(get_policy(f"{bad_module}:drifting"), cases=50)}
    assert not res["deterministic"].holds and not res["bounded"].holds
    assert res["deterministic"].counterexample and "live [" in res["deterministic"].counterexample
    res = {r.law: r for r in check_policy(get_policy(f"{bad_module}:never_idle"), cases=50)}
    assert not res["idle_when_empty"].holds and res["bounded"].holds


def test_the_command_exits_1_on_a_broken_policy_and_0_on_a_good_one(bad_module: str) -> None:
    res = CliRunner().invoke(main, ["policies", "--check", f"{bad_module}:never_idle"])
    assert res.exit_code == 1 and "idle_when_empty" in res.stdout and "NO" in res.stdout
    res = CliRunner().invoke(main, ["policies", "--check", "weighted", "--format", "json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["policy"] == "weighted" and all(law["holds"] for law in doc["laws"])
    res = CliRunner().invoke(main, ["policies", "--check", "nope"])
    assert res.exit_code != 0 and "unknown policy 'nope'" in res.stderr
