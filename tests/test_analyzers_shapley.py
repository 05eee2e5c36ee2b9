"""Shapley values of the closeness game: efficiency at every tick, agreement with a brute
force over coalitions, and the documented e-stop example."""

from __future__ import annotations

import math

import numpy as np
import pytest
from analyzers_support import default_sim_log
from conftest import Fixed, FromFunction

from analyzers.influence import analyze_effector, influence
from analyzers.shapley import coalitions, shapley_matrix, shapley_slots
from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, hz, millis, seconds
from bbs_replay.policies import get_policy
from bbs_replay.replay import WhatIf, fuse_table, live_table, prepare, replay_log
from bbs_replay.runlog import RunLog, from_memory

TOL = 1e-9


@pytest.fixture
def sim_log() -> RunLog:
    return default_sim_log()


P_MAX = 100.0


def _mixed_log(idle: Idle) -> RunLog:
    """Four behaviors: overrides now and then, a zero-priority one, gaps (idle ticks), and a
    range narrow enough to clamp."""

    def pulse(period_s: float, duty: float, ballot: Ballot):  # type: ignore[no-untyped-def]
        def fn(t_ns: int, readings: object) -> list[Ballot]:
            return [ballot] if (t_ns / 1e9) % period_s < duty * period_s else []

        return fn

    agent = Agent(p_max=P_MAX)
    agent.add(
        FromFunction("a", hz(7), pulse(3.0, 0.6, Ballot("out", 1.5, 2.0, millis(200)))),
        FromFunction("b", hz(5), pulse(2.0, 0.5, Ballot("out", -0.7, 5.0, millis(300)))),
        FromFunction("brake", hz(10), pulse(5.0, 0.2, Ballot("out", 3.0, P_MAX, millis(120)))),
        FromFunction("wander", hz(2), pulse(4.0, 0.7, Ballot("out", 0.4, 0.0, millis(700)))),
        Fixed("late", hz(3), [Ballot("out", -2.0, P_MAX, millis(50))], phase_ns=millis(20)),
        Effector("out", hz(20), lo=-1.0, hi=1.2, idle=idle),
    )
    sink = MemorySink()
    agent.run(seconds(20), seed=1, sinks=[sink])
    return from_memory(sink)


def _check_efficiency(log: RunLog) -> None:
    prep = prepare(log)
    for eff in prep.specs:
        ei = analyze_effector(prep, eff, "weighted")
        assert ei.phi is not None
        weighted = get_policy("weighted")
        table = live_table(prep, eff, weighted)
        nb = len(table.behaviors)
        empty = fuse_table(table, prep.specs[eff], weighted, include=np.zeros(nb, bool)).value
        logged = log.outputs.filter(log.outputs["effector"] == eff)["value"].to_numpy()
        np.testing.assert_allclose(ei.phi.sum(axis=0), np.abs(logged - empty), rtol=0, atol=TOL)


def test_shapley_values_sum_to_the_distance_from_the_empty_output_on_the_simulation(
    sim_log: RunLog,
) -> None:
    _check_efficiency(sim_log)


@pytest.mark.parametrize("idle", [Idle.fixed(0.25), Idle.hold(-0.5)])
def test_shapley_efficiency_with_overrides_zero_priority_idle_and_clamps(idle: Idle) -> None:
    log = _mixed_log(idle)
    modes = set(log.outputs["mode"].to_list())
    assert modes == {"FUSED", "OVERRIDE", "FALLBACK", "IDLE"}
    assert log.outputs["clamped"].any()
    _check_efficiency(log)


@pytest.mark.parametrize("idle", [Idle.fixed(0.25), Idle.hold(-0.5)])
def test_shapley_matches_brute_force_over_coalitions(idle: Idle) -> None:
    log = _mixed_log(idle)
    prep = prepare(log)
    table = prep.slot_table("out")
    spec = prep.specs["out"]
    nb = len(table.behaviors)
    weighted = get_policy("weighted")
    lt = live_table(prep, "out", weighted)
    assert lt.behaviors == table.behaviors
    values = np.vstack([fuse_table(lt, spec, weighted, include=m).value
                        for m in coalitions(nb)])  # fmt: skip
    values = -np.abs(values - values[-1])  # the closeness game
    expected = np.zeros((nb, values.shape[1]))
    for k, m in enumerate(coalitions(nb)):
        for j in range(nb):
            if m[j]:
                continue
            s = int(m.sum())
            w = math.factorial(s) * math.factorial(nb - s - 1) / math.factorial(nb)
            expected[j] += w * (values[k | (1 << j)] - values[k])
    np.testing.assert_allclose(shapley_slots(table, spec, prep.p_max), expected, atol=1e-12)


def test_shapley_matrix_rows_sum_to_the_grand_coalition_minus_the_empty_one() -> None:
    for nb in (1, 2, 5):
        c = shapley_matrix(nb)
        total = c.sum(axis=0)
        expect = np.zeros(1 << nb)
        expect[-1], expect[0] = 1.0, -1.0
        np.testing.assert_allclose(total, expect, atol=1e-12)


def test_generic_policy_shapley_efficiency() -> None:
    log = _mixed_log(Idle.hold(0.0))
    for policy in ("priority_wta", "weighted_median"):
        ei = influence(log, policy)["out"]
        assert ei.phi is not None and ei.tw.value is not None
        names = ei.tw.behaviors
        empty = replay_log(log, policy, WhatIf(drop=tuple(names)))["out"].value
        np.testing.assert_allclose(ei.phi.sum(axis=0), np.abs(ei.tw.value - empty), atol=TOL)


def test_shapley_capped_by_the_number_of_behaviors() -> None:
    log = _mixed_log(Idle.fixed(0.0))
    prep = prepare(log)
    ei = analyze_effector(prep, "out", "weighted", max_shapley=3)
    assert ei.phi is None
    assert ei.shapley_note is not None and "at most 3" in ei.shapley_note


@pytest.mark.parametrize("policy", ["weighted", "priority_wta"])
def test_an_estop_holding_the_idle_value_is_credited_not_the_one_it_overrides(
    policy: str,
) -> None:
    """docs/analyzers.md: a p_max e-stop holds the output at 0, the idle value, against a
    behavior voting 1: the e-stop gets +0.5 per tick, the overridden one -0.5."""
    agent = Agent(p_max=P_MAX)
    agent.add(
        Fixed("estop", hz(10), [Ballot("out", 0.0, P_MAX, millis(300))]),
        Fixed("go", hz(10), [Ballot("out", 1.0, 5.0, millis(300))]),
        Effector("out", hz(10), idle=Idle.fixed(0.0)),
    )
    sink = MemorySink()
    agent.run(seconds(2), seed=1, sinks=[sink])
    ei = influence(from_memory(sink), policy)["out"]
    assert ei.phi is not None
    j = {b: k for k, b in enumerate(ei.tw.behaviors)}
    np.testing.assert_allclose(ei.phi[j["estop"]], 0.5, atol=1e-12)
    np.testing.assert_allclose(ei.phi[j["go"]], -0.5, atol=1e-12)
    np.testing.assert_allclose(ei.tw.weight[j["estop"]], 1.0)
