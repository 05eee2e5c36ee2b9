"""Replaying a run under its own policy reproduces every live output bit for bit, with the
generic engine (the live code) and the batch engine (vectorized ``weighted``)."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import polars as pl
from conftest import Counter, FromFunction
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, hz, millis, seconds
from bbs_replay.replay import compare, replay_log
from bbs_replay.runlog import RunLog, from_memory

P_MAX = 50.0


@st.composite
def agents(draw: st.DrawFn) -> tuple[Agent, int]:
    """Random agents: rates, phases, jitter, latency, lifetimes, priorities incl. 0 and p_max,
    value grids that make ties and exact zeros (signed too) likely."""
    supersede = draw(st.booleans())
    policy = draw(
        st.sampled_from(
            [
                "weighted",
                "weighted",
                "consume_once",
                "wta_incumbent",
                "decay",
                "weighted_median",
                "rate_normalized",
                "damn",
            ]
        )
    )
    agent = Agent(p_max=P_MAX, policy=policy, supersede=supersede)
    n_eff = draw(st.integers(1, 2))
    effs = []
    for i in range(n_eff):
        name = f"e{i}"
        idle = draw(st.sampled_from([Idle.hold(0.0), Idle.hold(5.0), Idle.fixed(-0.5)]))
        lo = draw(st.sampled_from([-1.0, -3.0, -np.inf]))
        hi = draw(st.sampled_from([1.0, 2.5, np.inf]))
        agent.add(
            Effector(
                name,
                millis(draw(st.integers(20, 120))),
                phase_ns=millis(draw(st.integers(0, 30))),
                jitter_ns=millis(draw(st.integers(0, 10))),
                lo=lo,
                hi=hi,
                idle=idle,
            )
        )
        effs.append(name)
    agent.add(Counter("count", hz(25)))
    for b in range(draw(st.integers(1, 5))):
        period = millis(draw(st.integers(15, 700)))
        life = millis(draw(st.integers(1, 900)))
        prios = draw(
            st.lists(st.sampled_from([0.0, 0.0, 1.0, 2.5, 7.0, P_MAX]), min_size=1, max_size=4)
        )
        targets = draw(st.lists(st.sampled_from(effs), min_size=1, max_size=2, unique=True))
        rng_seed = draw(st.integers(0, 2**16))

        def fn(
            t: int, readings: Any, prios=prios, targets=targets, life=life, rng_seed=rng_seed
        ) -> list[Ballot]:
            rng = random.Random(rng_seed * 1_000_003 + t)
            return [
                Ballot(
                    e,
                    rng.choice([-2.0, -0.0, 0.0, 0.3, 1.0, 4.0, rng.uniform(-3, 3)]),
                    rng.choice(prios),
                    max(1, life + rng.randint(-2, 2)),
                )
                for e in targets
            ]

        agent.add(
            FromFunction(
                f"b{b}",
                period,
                fn,
                sensors=["count"],
                phase_ns=millis(draw(st.integers(0, 50))),
                jitter_ns=min(period - 1, millis(draw(st.integers(0, 15)))),
                latency_ns=millis(draw(st.sampled_from([0, 0, 3, 40]))),
            )
        )
    return agent, draw(st.integers(0, 1000))


def run_log(agent: Agent, seed: int, duration_s: float = 4.0) -> RunLog:
    sink = MemorySink()
    agent.run(seconds(duration_s), seed=seed, sinks=[sink])
    return from_memory(sink)


def assert_reproduces(log: RunLog, engine: Any) -> None:
    replayed = replay_log(log, log.config.policy, engine=engine)
    for eff, rep in replayed.items():
        live = log.outputs.filter(pl.col("effector") == eff)
        row = compare(live, rep)
        assert row["max_abs_diff"] == 0.0, (eff, row)
        assert rep.value.tobytes() == live["value"].to_numpy().tobytes()  # bit for bit
        assert rep.mode.tolist() == [
            {"FUSED": 1, "OVERRIDE": 2, "FALLBACK": 3, "IDLE": 4}[m] for m in live["mode"]
        ]
        assert rep.winner == live["winner"].to_list()
        assert rep.n_live.tolist() == live["n_live"].to_list()
        assert rep.clamped.tolist() == live["clamped"].to_list()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agents())
def test_replay_under_the_live_policy_reproduces_every_output_bit_for_bit(
    case: tuple[Agent, int],
) -> None:
    agent, seed = case
    log = run_log(agent, seed)
    assert_reproduces(log, "generic")
    assert_reproduces(log, "auto")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agents())
def test_the_batch_engine_equals_the_generic_engine_for_weighted(
    case: tuple[Agent, int],
) -> None:
    agent, seed = case
    log = run_log(agent, seed)
    if not log.config.supersede:
        return
    gen = replay_log(log, "weighted", engine="generic")
    bat = replay_log(log, "weighted", engine="batch")
    for eff in gen:
        g, b = gen[eff], bat[eff]
        assert b.engine == "batch" and g.engine == "generic"
        assert g.value.tobytes() == b.value.tobytes()
        assert g.mode.tolist() == b.mode.tolist()
        assert g.winner == b.winner
        assert g.n_live.tolist() == b.n_live.tolist()
        assert g.clamped.tolist() == b.clamped.tolist()
        assert g.errors == b.errors == 0


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agents(), st.integers(1, 40))
def test_the_batch_engine_is_the_same_whatever_its_block_size(
    case: tuple[Agent, int], block: int
) -> None:
    import bbs_replay.replay.batch as replay_mod

    agent, seed = case
    log = run_log(agent, seed, duration_s=2.0)
    if not log.config.supersede:
        return
    whole = replay_log(log, "weighted", engine="batch")
    saved = replay_mod.BLOCK_TICKS
    replay_mod.BLOCK_TICKS = block
    try:
        blocked = replay_log(log, "weighted", engine="batch")
    finally:
        replay_mod.BLOCK_TICKS = saved
    for eff in whole:
        assert whole[eff].value.tobytes() == blocked[eff].value.tobytes()
        assert whole[eff].winner == blocked[eff].winner
        assert whole[eff].mode.tolist() == blocked[eff].mode.tolist()
        assert whole[eff].clamped.tolist() == blocked[eff].clamped.tolist()


def test_an_overflowing_weighted_mean_is_idle_in_both_engines_as_live() -> None:
    """p*x overflows to ±inf, their sum is NaN: the live effector refuses the value and
    holds idle (a fault event); both replay engines do the same, with the same error."""
    agent = Agent(p_max=P_MAX).add(
        FromFunction("up", hz(10), lambda t, r: [Ballot("e0", 1.7e308, 40.0, millis(150))]),
        FromFunction("down", hz(10), lambda t, r: [Ballot("e0", -1.7e308, 40.0, millis(150))]),
        Effector("e0", hz(10), lo=-1.0, hi=1.0, idle=Idle.fixed(0.25)),
    )
    sink = MemorySink()
    agent.run(seconds(1), sinks=[sink])
    log = from_memory(sink)
    assert set(log.outputs["mode"]) == {"IDLE"} and set(log.outputs["value"]) == {0.25}
    assert sum(e.kind == "fault" for e in sink.events) == 10
    gen = replay_log(log, "weighted", engine="generic")["e0"]
    bat = replay_log(log, "weighted", engine="batch")["e0"]
    for rep in (gen, bat):
        assert rep.value.tobytes() == log.outputs["value"].to_numpy().tobytes()
        assert set(rep.mode.tolist()) == {4} and rep.errors == 10
    assert bat.first_error == gen.first_error and "returned nan" in (gen.first_error or "")
