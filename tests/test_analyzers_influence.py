"""Influence metrics on hand-made runs with known answers (to 1e-9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from analyzers_support import default_sim_log
from conftest import Fixed, FromFunction

from analyzers.influence import Window, by_behavior, influence, influence_rows, resolve_window
from analyzers.ticks import _generic, tick_weights
from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, hz, millis, seconds
from bbs_replay.errors import ConfigError
from bbs_replay.policies import get_policy
from bbs_replay.replay import prepare
from bbs_replay.runlog import RunLog, from_memory

TOL = 1e-9


@pytest.fixture
def sim_log() -> RunLog:
    return default_sim_log()


P_MAX = 100.0


def run(*behaviors: object, duration_s: float = 10.0, idle: Idle | None = None,
        lo: float = -10.0, hi: float = 10.0, policy: str = "weighted") -> RunLog:  # fmt: skip
    agent = Agent(p_max=P_MAX, policy=policy)
    agent.add(*behaviors, Effector("out", hz(10), lo=lo, hi=hi, idle=idle or Idle.fixed(0.0)))  # type: ignore[arg-type]
    sink = MemorySink()
    agent.run(seconds(duration_s), seed=0, sinks=[sink])
    return from_memory(sink)


def rows_of(log: RunLog, policy: str | None = None, **kw: object) -> dict[str, dict[str, object]]:
    return {r["behavior"]: r for r in influence_rows(log, policy, **kw)}  # type: ignore[arg-type]


def while_(t0_s: float, t1_s: float, ballot: Ballot):  # type: ignore[no-untyped-def]
    def fn(t_ns: int, readings: object) -> list[Ballot]:
        return [ballot] if seconds(t0_s) <= t_ns < seconds(t1_s) else []

    return fn


def test_two_fixed_priorities_weight_shares_loo_and_shapley() -> None:
    log = run(
        Fixed("a", hz(10), [Ballot("out", 0.0, 1.0, millis(150))]),
        Fixed("b", hz(10), [Ballot("out", 4.0, 3.0, millis(150))]),
    )
    assert log.outputs.height == 100
    assert np.allclose(log.outputs["value"].to_numpy(), 3.0)
    r = rows_of(log)
    assert r["a"]["weight_share"] == pytest.approx(0.25, abs=TOL)
    assert r["b"]["weight_share"] == pytest.approx(0.75, abs=TOL)
    assert r["a"]["presence"] == pytest.approx(1.0, abs=TOL)
    # without a the output is 4 (|3 - 4| = 1), without b it is 0 (|3 - 0| = 3)
    assert r["a"]["loo_mean_abs"] == pytest.approx(1.0, abs=TOL)
    assert r["b"]["loo_mean_abs"] == pytest.approx(3.0, abs=TOL)
    # outputs out(∅)=0, out(a)=0, out(b)=4, out(ab)=3; the closeness game w(S) = -|out(S) - 3|:
    # w(∅)=-3, w(a)=-3, w(b)=-1, w(ab)=0: phi_a = (0 + 1)/2, phi_b = (2 + 3)/2
    assert r["a"]["shapley_mean"] == pytest.approx(0.5, abs=TOL)
    assert r["b"]["shapley_mean"] == pytest.approx(2.5, abs=TOL)
    assert r["a"]["shapley_mean_abs"] == pytest.approx(0.5, abs=TOL)
    assert r["a"]["override_share"] == 0.0 and r["a"]["suppressed_share"] == 0.0
    assert r["a"]["vote_rate_hz"] == pytest.approx(10.0, abs=TOL)
    assert r["a"]["mean_lifetime_s"] == pytest.approx(0.15, abs=TOL)
    assert r["b"]["mean_priority"] == pytest.approx(3.0, abs=TOL)
    assert r["a"]["votes_per_tick"] == pytest.approx(1.0, abs=TOL)


def test_presence_half_the_time_and_suppressed_zero_priority() -> None:
    log = run(
        FromFunction("half", hz(10), while_(0.0, 5.0, Ballot("out", 2.0, 5.0, millis(50)))),
        Fixed("wander", hz(10), [Ballot("out", 1.0, 0.0, millis(150))]),
    )
    r = rows_of(log)
    assert r["half"]["presence"] == pytest.approx(0.5, abs=TOL)
    assert r["wander"]["presence"] == pytest.approx(1.0, abs=TOL)
    # ignored while half is live, alone (fallback, 1/1) afterwards
    assert r["wander"]["suppressed_share"] == pytest.approx(0.5, abs=TOL)
    assert r["wander"]["weight_share"] == pytest.approx(0.5, abs=TOL)
    assert r["half"]["weight_share"] == pytest.approx(0.5, abs=TOL)
    # LOO: without half the output is 1 instead of 2 for 50 ticks; without wander, the
    # second half idles at 0 instead of 1
    assert r["half"]["loo_mean_abs"] == pytest.approx(0.5, abs=TOL)
    assert r["wander"]["loo_mean_abs"] == pytest.approx(0.5, abs=TOL)


def test_two_zero_priority_votes_share_equally_and_idle_counts_zero() -> None:
    log = run(
        FromFunction("x", hz(10), while_(0.0, 5.0, Ballot("out", 1.0, 0.0, millis(50)))),
        FromFunction("y", hz(10), while_(0.0, 5.0, Ballot("out", 3.0, 0.0, millis(50)))),
    )
    r = rows_of(log)
    assert r["x"]["weight_share"] == pytest.approx(0.25, abs=TOL)  # 1/2 at half the ticks
    assert r["y"]["weight_share"] == pytest.approx(0.25, abs=TOL)
    assert r["x"]["suppressed_share"] == 0.0


def test_override_for_a_known_span() -> None:
    log = run(
        Fixed("base", hz(10), [Ballot("out", 1.0, 2.0, millis(150))]),
        FromFunction("brake", hz(10), while_(2.0, 4.0, Ballot("out", -1.0, P_MAX, millis(50)))),
    )
    r = rows_of(log)
    assert r["brake"]["override_share"] == pytest.approx(0.2, abs=TOL)
    assert r["brake"]["weight_share"] == pytest.approx(0.2, abs=TOL)
    assert r["base"]["weight_share"] == pytest.approx(0.8, abs=TOL)
    assert r["base"]["override_share"] == 0.0
    assert r["brake"]["loo_mean_abs"] == pytest.approx(0.2 * 2.0, abs=TOL)
    # in the window of the override alone
    w = Window(seconds(2.0), seconds(4.0))
    rw = rows_of(log, window=w)
    assert rw["brake"]["override_share"] == pytest.approx(1.0, abs=TOL)
    assert rw["base"]["presence"] == pytest.approx(1.0, abs=TOL)
    assert rw["base"]["weight_share"] == 0.0
    assert rw["brake"]["vote_rate_hz"] == pytest.approx(10.0, abs=TOL)


def test_latest_override_wins_and_the_other_gets_nothing() -> None:
    log = run(
        Fixed("early", hz(10), [Ballot("out", 1.0, P_MAX, millis(150))]),
        Fixed("late", hz(10), [Ballot("out", 2.0, P_MAX, millis(150))]),
    )  # same arrival times: the later cast (larger seq) wins
    r = rows_of(log)
    assert r["late"]["override_share"] == pytest.approx(1.0, abs=TOL)
    assert r["early"]["override_share"] == pytest.approx(0.0, abs=TOL)
    assert r["early"]["loo_mean_abs"] == 0.0 and r["late"]["loo_mean_abs"] == 1.0


@pytest.mark.parametrize("policy", ["weighted", "weighted_accumulate", "consume_once"])
def test_vectorized_paths_agree_with_the_generic_loop(sim_log: RunLog, policy: str) -> None:
    prep = prepare(sim_log)
    pol = get_policy(policy)
    for eff in prep.specs:
        fast = tick_weights(prep, eff, pol)
        slow = _generic(prep, eff, pol)
        assert fast.path != "generic"
        assert fast.behaviors == slow.behaviors
        np.testing.assert_array_equal(fast.live, slow.live)
        np.testing.assert_array_equal(fast.count, slow.count)
        np.testing.assert_array_equal(fast.override, slow.override)
        np.testing.assert_array_equal(fast.suppressed, slow.suppressed)
        np.testing.assert_allclose(fast.weight, slow.weight, rtol=0, atol=TOL)
        assert fast.value is not None and slow.value is not None
        np.testing.assert_array_equal(fast.value, slow.value)


@pytest.mark.parametrize("policy", ["weighted_accumulate", "consume_once"])
def test_the_interval_form_agrees_with_the_live_table_form(sim_log: RunLog, policy: str) -> None:
    """A policy without a batch form but with Equation 1's attribution uses the interval
    form (difference arrays); the built-ins use the compiled live-table form: the same."""
    from analyzers.ticks import _intervals, live_table

    prep = prepare(sim_log)
    pol = get_policy(policy)
    for eff in prep.specs:
        a = _intervals(prep, eff, pol)
        b = pol.attributes.on_table(live_table(prep, eff, pol))
        for key in ("live", "count", "override", "suppressed"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        np.testing.assert_allclose(a.weight, b.weight, rtol=0, atol=TOL)


def test_weight_shares_of_a_tick_sum_to_one_unless_idle(sim_log: RunLog) -> None:
    for policy in ("weighted", "priority_wta", "plain_mean", "consume_once"):
        for ei in influence(sim_log, policy, shapley=False).values():
            tw = ei.tw
            s = tw.weight.sum(axis=0)
            idle = tw.count.sum(axis=0) == 0
            np.testing.assert_allclose(s[~idle], 1.0, atol=TOL)
            assert (s[idle] == 0).all()


def test_other_policy_rows_use_that_policys_counted_votes(sim_log: RunLog) -> None:
    wta = by_behavior(influence_rows(sim_log, "priority_wta", shapley=False), "weight_share")
    live = by_behavior(influence_rows(sim_log, shapley=False), "weight_share")
    assert wta.keys() == live.keys()
    assert wta != live
    co = by_behavior(influence_rows(sim_log, "consume_once", shapley=False), "votes_per_tick")
    assert all(v is None or v >= 1.0 for v in co.values())


def test_window_outside_the_log_or_empty_is_refused() -> None:
    log = run(Fixed("a", hz(10), [Ballot("out", 0.0, 1.0, millis(150))]))
    with pytest.raises(ConfigError, match="outside the log"):
        resolve_window(log, seconds(50), seconds(60))
    with pytest.raises(ConfigError, match="empty"):
        resolve_window(log, seconds(5), seconds(5))
    w = resolve_window(log, seconds(5), seconds(500))
    assert w.start_ns == seconds(5) and w.end_ns <= seconds(10) + 1
    with pytest.raises(ConfigError, match="no effector"):
        influence(log, effectors=["nope"])


def test_the_report_is_the_same_with_its_effectors_in_threads_or_one_by_one(
    sim_log: RunLog, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json
    import os

    from analyzers.report import build_report
    from analyzers.ticks import _TABLES

    def report(cores: int) -> str:
        monkeypatch.setattr(os, "cpu_count", lambda: cores)
        _TABLES.clear()  # nothing shared from the other run
        rep = build_report(sim_log, policies=["plain_mean", "priority_wta"])
        return json.dumps(rep, sort_keys=True, default=str)

    assert len(sim_log.config.effectors) >= 2  # so that two threads run
    one = report(1)
    assert report(2) == one
    assert report(2) == one



def test_a_users_policy_runs_in_one_thread_in_the_report_even_with_a_batch_form(
    sim_log: RunLog, tmp_path: Path
) -> None:
    # its Python function may still be called per tick (the generic attribution): a user's
    # policy is never asked to be thread-safe, so the report keeps it on one thread
    import threading

    from analyzers.report import build_report

    example = Path(__file__).resolve().parents[1] / "examples" / "batch_policy.py"
    probe = tmp_path / "threadprobe.py"
    probe.write_text(
        "import dataclasses, importlib.util, threading\n"
        f"spec = importlib.util.spec_from_file_location('ex_batch', {str(example)!r})\n"
        "ex = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(ex)\n"
        "NAMES = set()\n"
        "def fuse(live, ctx):\n"
        "    NAMES.add(threading.current_thread().name)\n"
        "    return ex.loudest(live, ctx)\n"
        "PROBE = dataclasses.replace(ex.LOUDEST, name='loudest_probe', fuse=fuse)\n"
    )
    spec = f"{probe}:PROBE"
    assert get_policy(spec).batch is not None and len(sim_log.config.effectors) >= 2
    build_report(sim_log, policies=[spec], with_seed_claim=False)
    import sys

    mod = next(m for m in list(sys.modules.values())
               if getattr(m, "__file__", None) == str(probe))  # fmt: skip
    assert {threading.main_thread().name} == mod.NAMES
