"""Replaying a run under its own policy reproduces every live output bit for bit, with every
engine: ``live`` (the live effector's loop), ``generic`` (compiled live sets, the per-tick
policy) and ``batch`` (every built-in's compiled batch form), and whatever the block size."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import polars as pl
import pytest
from conftest import Counter, FromFunction
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, hz, millis, seconds
from bbs_replay.policies import available
from bbs_replay.replay import ENGINES, compare, prepare, replay_effector, replay_log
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
                "weighted_accumulate",
                "consume_once",
                "plain_mean",
                "priority_wta",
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
    for engine in ENGINES:
        assert_reproduces(log, engine)


def assert_same(a: Any, b: Any) -> None:
    assert a.value.tobytes() == b.value.tobytes()
    assert a.mode.tolist() == b.mode.tolist()
    assert a.winner == b.winner
    assert a.n_live.tolist() == b.n_live.tolist()
    assert a.clamped.tolist() == b.clamped.tolist()
    assert (a.errors, a.first_error) == (b.errors, b.first_error)


POLICIES = [p.name for p in available()]
#: the built-ins with a batch form (all but twist_mux, which reads triggers and readings)
BATCHED = [p.name for p in available() if p.batch is not None]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agents())
def test_every_engine_gives_the_same_bits_under_every_built_in_policy(
    case: tuple[Agent, int],
) -> None:
    """Not only the live policy: each built-in re-fuses the same log (supersede on or off,
    as drawn) to the same bits in the batch, generic and live engines."""
    agent, seed = case
    log = run_log(agent, seed, duration_s=2.0)
    prep = prepare(log)
    for policy in POLICIES:
        ref = replay_log(log, policy, engine="live", prepared=prep)
        batch = ("batch",) if policy in BATCHED else ()
        for engine in (*batch, "generic"):
            got = replay_log(log, policy, engine=engine, prepared=prep)
            for eff in ref:
                assert got[eff].engine == engine
                assert_same(got[eff], ref[eff])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agents(), st.integers(1, 40), st.sampled_from(BATCHED))
def test_the_engines_are_the_same_whatever_their_block_size(
    case: tuple[Agent, int], block: int, policy: str
) -> None:
    """Blocks carry the live sets (slots, held votes) and a policy's state (the incumbent)
    from one block to the next."""
    import bbs_replay.replay.batch as replay_mod
    import bbs_replay.replay.generic as generic_mod

    agent, seed = case
    log = run_log(agent, seed, duration_s=2.0)
    ref = replay_log(log, policy, engine="live")
    saved = replay_mod.BLOCK_TICKS
    replay_mod.BLOCK_TICKS = generic_mod.BLOCK_TICKS = block
    try:
        got = {e: replay_log(log, policy, engine=e) for e in ("batch", "generic")}
    finally:
        replay_mod.BLOCK_TICKS = generic_mod.BLOCK_TICKS = saved
    for eff in ref:
        assert_same(got["batch"][eff], ref[eff])
        assert_same(got["generic"][eff], ref[eff])


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agents(), st.sampled_from(BATCHED), st.integers(0, 2**10))
def test_a_coalition_over_the_shared_live_table_is_a_replay_of_its_votes_alone(
    case: tuple[Agent, int], policy: str, bits: int
) -> None:
    """``fuse_table`` with a behavior mask (leave-one-out, Shapley) gives the bits of a
    replay of only those behaviors' votes."""
    import numpy as np

    from bbs_replay.policies import get_policy
    from bbs_replay.replay import fuse_table, live_table, replay_prepared

    agent, seed = case
    log = run_log(agent, seed, duration_s=2.0)
    prep = prepare(log)
    pol = get_policy(policy)
    for eff in prep.specs:
        table = live_table(prep, eff, pol)
        mask = np.array([(bits >> j) & 1 == 1 for j in range(len(table.behaviors))], dtype=bool)
        keep = [b for b, m in zip(table.behaviors, mask.tolist(), strict=True) if m]
        ref = replay_prepared(prep, eff, pol, behaviors=keep, engine="live")
        assert_same(fuse_table(table, prep.specs[eff], pol, include=mask), ref)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(agents())
def test_the_shapley_kernels_leave_one_out_is_the_live_tables_bit_for_bit(
    case: tuple[Agent, int],
) -> None:
    """The report takes ``weighted``'s leave-one-out distances from the Shapley kernel's
    coalitions (``shapley_loo_slots``) instead of one masked pass per behavior over the live
    table (``loo_table``): the same bits, and the same Shapley values as ``shapley_slots``."""

    from analyzers.influence import analyze_effector
    from analyzers.shapley import loo_table, shapley_loo_slots, shapley_slots
    from analyzers.ticks import slot_table
    from bbs_replay.policies import get_policy
    from bbs_replay.replay import fuse_table, live_table

    agent, seed = case
    log = run_log(agent, seed, duration_s=2.0)
    prep = prepare(log)
    pol = get_policy("weighted")
    for eff in prep.specs:
        if not prep.supersede:
            continue  # the slot table is weighted-with-supersede's (on_slots)
        spec = prep.specs[eff]
        table = live_table(prep, eff, pol)
        full = fuse_table(table, spec, pol).value
        phi, loo = shapley_loo_slots(slot_table(prep, eff), spec, prep.p_max)
        assert loo.tobytes() == loo_table(table, spec, pol, full).tobytes()
        assert phi.tobytes() == shapley_slots(slot_table(prep, eff), spec, prep.p_max).tobytes()
        ei = analyze_effector(prep, eff, pol)
        assert ei.loo.tobytes() == loo.tobytes()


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
    reps = [replay_log(log, "weighted", engine=e)["e0"] for e in ("live", "generic", "batch")]
    for rep in reps:
        assert rep.value.tobytes() == log.outputs["value"].to_numpy().tobytes()
        assert set(rep.mode.tolist()) == {4} and rep.errors == 10
        assert rep.first_error == reps[0].first_error
    assert "returned nan" in (reps[0].first_error or "")


def test_a_tick_the_kernel_defers_is_fused_by_the_per_tick_policy(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """damn with a vote at 1e300 on an unbounded effector: the grid index exceeds 2**52, so
    the kernel defers those ticks to the per-tick policy (Python's exact integers, which
    here overflow: the same error as live); decay with an age beyond 2**52 ns likewise.
    Same bits and errors as the live engine."""
    import numpy as np

    import bbs_replay.replay.batch as replay_mod
    from bbs_replay import Vote, get_policy
    from bbs_replay.runlog import EffectorSpec, votes_frame

    deferred: list[int] = []
    real = replay_mod.per_tick

    def spy(*args: Any) -> None:
        deferred.append(args[2])
        real(*args)

    monkeypatch.setattr(replay_mod, "per_tick", spy)
    day = 86_400 * 10**9
    cases = {
        "damn": [Vote("big", "e", 1e300, 2.0, 10**9, 0, 0, 0),
                 Vote("small", "e", -1.0, 1.0, 10**9, 0, 0, 1)],
        "decay": [Vote("old", "e", 3.0, 2.0, 2**62, 0, 0, 0),
                  Vote("new", "e", -1.0, 1.0, 2**62, 60 * day, 60 * day, 1)],
    }  # fmt: skip
    for policy, votes in cases.items():
        cols = {k: [getattr(x, k) for x in votes] for k in ("behavior", "effector", "value",
                "priority", "lifetime_ns", "cast_ns", "arrival_ns", "seq")}  # fmt: skip
        frame = votes_frame(cols)
        ticks = np.array([0, 10**8, 60 * day, 60 * day + 10**8], dtype=np.int64)
        spec = EffectorSpec("e", -np.inf, np.inf, Idle.hold(0.0))
        pol = get_policy(policy)
        deferred.clear()
        runs = [replay_effector(frame, ticks, spec, pol, p_max=P_MAX, supersede=True,
                                engine=e) for e in ("live", "batch")]  # fmt: skip
        assert deferred, policy
        assert_same(runs[1], runs[0])  # the same values, and the same errors where it raises


def test_numbas_exp_is_libms_bit_for_bit() -> None:
    """The kernels' math.exp must be the one CPython calls (numpy's differs in the last
    bit): decay and damn depend on it."""
    import math

    import numpy as np
    from numba import njit

    @njit(cache=False)
    def exps(a: Any) -> Any:
        out = np.empty_like(a)
        for i in range(a.size):
            out[i] = math.exp(a[i])
        return out

    rng = np.random.default_rng(0)
    a = np.concatenate([rng.uniform(-745, 0, 100_000), -rng.exponential(1, 100_000),
                        rng.normal(0, 3, 100_000)])  # fmt: skip
    ref = np.array([math.exp(x) for x in a.tolist()])
    assert exps(a).tobytes() == ref.tobytes()


def one_effectors_votes(rows: list[tuple[int, str, float, float, int, int]]) -> pl.DataFrame:
    """The votes frame of rows ``(time, behavior, value, priority, lifetime, seq)`` on
    effector ``e``, each vote cast and arrived at its time."""
    from bbs_replay.runlog import votes_frame

    return votes_frame({
        "behavior": [r[1] for r in rows], "effector": ["e"] * len(rows),
        "value": [r[2] for r in rows], "priority": [r[3] for r in rows],
        "lifetime_ns": [r[4] for r in rows], "cast_ns": [r[0] for r in rows],
        "arrival_ns": [r[0] for r in rows], "seq": [r[5] for r in rows],
    })  # fmt: skip


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["a", "b", "c", "d"]),
            st.one_of(st.sampled_from([-1.0, -0.5, -0.0, 0.0, 0.25, 0.5, 1.0, 2.0]),
                      st.floats(-3, 3, allow_nan=False)),
            st.sampled_from([0.0, 1.0, 1.0, 2.0, 0.5, 7.0]),
            st.integers(1, 400),
        ),
        min_size=1,
        max_size=12,
    ),
    st.sampled_from(["damn", "damn:step=0.05,sigma=0.2", "damn:step=0.25,sigma=0.05",
                     "damn:step=0.001,sigma=1"]),
    st.sampled_from([(-1.0, 1.0), (-3.0, 3.0), (-np.inf, np.inf), (0.0, 0.5)]),
)
def test_damns_pruned_search_picks_the_per_tick_candidate(
    votes: list[tuple[str, float, float, int]], policy: str, rng: tuple[float, float]
) -> None:
    """The compiled damn skips candidates that cannot win (branch and bound): on live sets
    made for ties (mirror values, equal priorities, signed zeros) and several grids it picks
    the per-tick policy's candidate, bit for bit."""
    from bbs_replay import get_policy
    from bbs_replay.runlog import EffectorSpec

    rows = sorted(((k * 10**6, b, x, p, life * 10**6, k) for k, (b, x, p, life)
                   in enumerate(votes)), key=lambda r: r[0])  # fmt: skip
    frame = one_effectors_votes(rows)
    ticks = np.arange(0, 50 * 10**6, 10**6, dtype=np.int64)
    spec = EffectorSpec("e", rng[0], rng[1], Idle.hold(0.0))
    pol = get_policy(policy)
    for supersede in (True, False):
        ref, got = (replay_effector(frame, ticks, spec, pol, p_max=P_MAX, supersede=supersede,
                                    engine=e) for e in ("live", "batch"))  # fmt: skip
        assert_same(got, ref)


@pytest.mark.parametrize("odd", [math.nan, -2.0, -0.0])
def test_weighteds_walk_form_gives_the_per_tick_bits_whatever_the_priorities(odd: float) -> None:
    """Without supersede, weighted's walk form (``kernels.weighted_every``) adds every live
    vote's ``p * x``, which is the per-tick rule's sum only for priorities >= 0 (±0 adds
    nothing): a block holding a NaN or negative priority (a log breaking the contract) is
    fused the table's way; -0.0 is the walk's. Same bits as the live engine either way."""
    from bbs_replay import get_policy
    from bbs_replay.runlog import EffectorSpec

    rng = random.Random(7)
    rows = [(k * 10**6, rng.choice("abc"), rng.choice([-1.0, -0.0, 0.0, 2.0, rng.uniform(-3, 3)]),
             odd if k % 17 == 5 else rng.choice([0.0, 1.0, 2.5, P_MAX]), 40 * 10**6, k)
            for k in range(300)]  # fmt: skip
    frame = one_effectors_votes(rows)
    ticks = np.arange(0, 320 * 10**6, 3 * 10**6, dtype=np.int64)
    spec = EffectorSpec("e", -np.inf, np.inf, Idle.hold(0.0))
    for policy in ("weighted_accumulate", "consume_once"):
        pol = get_policy(policy)
        ref, got = (replay_effector(frame, ticks, spec, pol, p_max=P_MAX, supersede=False,
                                    engine=e) for e in ("live", "batch"))  # fmt: skip
        assert_same(got, ref)
