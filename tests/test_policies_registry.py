"""The policy registry: names, user policies by module:function, misbehaving policies."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from bbs_replay import FuseContext, Mode, PolicyError, Vote, available, get_policy
from bbs_replay.policies import run_policy


def test_every_registered_policy_has_a_one_line_summary() -> None:
    names = [p.name for p in available()]
    assert "weighted" in names
    for p in available():
        assert p.summary and "\n" not in p.summary and len(p.summary) <= 76


def test_an_unknown_policy_is_named_in_the_error() -> None:
    with pytest.raises(PolicyError, match="unknown policy 'nope'"):
        get_policy("nope")


def test_a_user_policy_loads_by_module_and_function(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "mypol.py").write_text(
        '"""My policies."""\n'
        "def biggest(live, ctx):\n"
        '    """the largest value wins"""\n'
        "    return max(v.value for v in live) if live else None\n"
        "def broken(live, ctx):\n"
        "    raise ZeroDivisionError('oops')\n"
        "def nan(live, ctx):\n"
        "    return float('nan')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    pol = get_policy("mypol:biggest")
    assert pol.summary == "the largest value wins"
    live = [Vote("a", "e", 1.0, 1.0, 10, 0, 0, 0), Vote("b", "e", 4.0, 0.0, 10, 0, 0, 1)]
    ctx = FuseContext(0, 100.0, "e")
    out = run_policy(pol, live, ctx)
    assert (out.value, out.mode) == (4.0, Mode.FUSED)
    assert run_policy(pol, [], ctx).mode is Mode.IDLE
    with pytest.raises(PolicyError, match="raised on effector 'e'.*ZeroDivisionError"):
        run_policy(get_policy("mypol:broken"), live, ctx)
    with pytest.raises(PolicyError, match="returned nan"):
        run_policy(get_policy("mypol:nan"), live, ctx)
    sys.modules.pop("mypol", None)


def test_a_user_policy_that_does_not_import_is_a_clear_error() -> None:
    with pytest.raises(PolicyError, match="cannot import module 'no_such_mod'"):
        get_policy("no_such_mod:fn")
    with pytest.raises(PolicyError, match="has no 'nofn'"):
        get_policy("bbs_replay.fusion:nofn")
