"""The fusion laws of design §2, as properties (hypothesis) and a few worked examples."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbs_replay import FuseContext, Idle, LiveSet, Mode, Vote
from bbs_replay.fusion import finish
from bbs_replay.policies.builtin import weighted

P_MAX = 100.0
NAMES = ["a", "b", "c", "d", "e", "f"]

values = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
pos_prio = st.floats(1e-3, P_MAX, exclude_max=True, allow_nan=False)


def vote(
    behavior: str, value: float, prio: float, *, arrival: int = 0, life: int = 10, seq: int = 0
) -> Vote:
    return Vote(behavior, "e", value, prio, life, arrival, arrival, seq)


def ctx(t: int = 0) -> FuseContext:
    return FuseContext(t, P_MAX, "e")


@st.composite
def live_sets(draw: st.DrawFn, min_size: int = 1, prio: st.SearchStrategy[float] = pos_prio):
    names = draw(st.lists(st.sampled_from(NAMES), min_size=min_size, max_size=6, unique=True))
    return [vote(n, draw(values), draw(prio), seq=i) for i, n in enumerate(sorted(names))]


@given(live_sets(prio=st.one_of(st.just(0.0), pos_prio)))
def test_output_lies_within_the_range_of_the_counted_votes(live: list[Vote]) -> None:
    out = weighted(live, ctx())
    counted = [v for v in live if v.priority > 0] or live
    assert out.value is not None
    assert min(v.value for v in counted) <= out.value <= max(v.value for v in counted)


@given(live_sets(), st.lists(values, min_size=1, max_size=4))
def test_zero_priority_votes_change_nothing_while_a_positive_vote_is_live(
    live: list[Vote], zeros: list[float]
) -> None:
    base = weighted(live, ctx())
    extra = [vote(f"z{i}", x, 0.0, seq=100 + i) for i, x in enumerate(zeros)]
    with_zeros = weighted(sorted(live + extra, key=lambda v: v.behavior), ctx())
    assert with_zeros == base
    assert base.mode is Mode.FUSED


@given(st.lists(values, min_size=1, max_size=6))
def test_only_zero_priority_votes_give_their_plain_mean(xs: list[float]) -> None:
    live = [vote(f"z{i}", x, 0.0, seq=i) for i, x in enumerate(xs)]
    out = weighted(live, ctx())
    assert out.mode is Mode.FALLBACK
    assert out.value == pytest.approx(math.fsum(xs) / len(xs), rel=1e-12, abs=1e-9)


@given(live_sets(), st.lists(st.tuples(values, st.integers(0, 5)), min_size=1, max_size=4))
def test_the_latest_max_priority_vote_alone_decides(
    live: list[Vote], overrides: list[tuple[float, int]]
) -> None:
    tops = [
        vote(f"o{i}", x, P_MAX, arrival=arr, seq=1000 + i) for i, (x, arr) in enumerate(overrides)
    ]
    out = weighted(sorted(live + tops, key=lambda v: v.behavior), ctx(10))
    latest = max(tops, key=lambda v: (v.arrival_ns, v.seq))
    assert out.mode is Mode.OVERRIDE
    assert out.value == latest.value
    assert out.winner == latest.behavior


def test_weighted_mean_of_two_behaviors_by_hand() -> None:
    live = [vote("a", 1.0, 1.0), vote("b", 5.0, 3.0, seq=1)]
    assert weighted(live, ctx()).value == (1.0 * 1 + 5.0 * 3) / 4


@given(st.lists(st.tuples(values, pos_prio), min_size=2, max_size=8))
def test_a_superseded_vote_no_longer_counts(history: list[tuple[float, float]]) -> None:
    ls = LiveSet(supersede=True)
    for i, (x, p) in enumerate(history):
        ls.add(vote("a", x, p, arrival=i, life=1000, seq=i))
    live = ls.live(len(history))
    assert [v.seq for v in live] == [len(history) - 1]


def test_a_superseded_vote_stays_gone_when_its_replacement_expires_first() -> None:
    ls = LiveSet(supersede=True)
    ls.add(vote("a", 1.0, 1.0, arrival=0, life=100, seq=0))
    ls.add(vote("a", 2.0, 1.0, arrival=5, life=1, seq=1))
    assert [v.value for v in ls.live(5)] == [2.0]
    assert ls.live(6) == []  # the older, longer-lived vote does not come back


@given(st.integers(0, 10**12), st.integers(1, 10**12), st.booleans(), st.booleans())
def test_a_vote_is_live_at_arrival_and_dead_at_arrival_plus_lifetime(
    arrival: int, life: int, supersede: bool, ask_before: bool
) -> None:
    ls = LiveSet(supersede=supersede)
    v = vote("a", 1.0, 1.0, arrival=arrival, life=life)
    ls.add(v)
    if ask_before and arrival > 0:
        assert ls.live(arrival - 1) == []
    assert ls.live(arrival) == [v]
    assert ls.live(arrival + life - 1) == [v]
    assert ls.live(arrival + life) == []
    assert v.is_live(arrival) and not v.is_live(v.expires_ns) and v.expires_ns == arrival + life


def test_without_supersede_every_live_vote_of_a_behavior_counts() -> None:
    ls = LiveSet(supersede=False)
    for i in range(3):
        ls.add(vote("fast", 1.0, 1.0, arrival=i, life=10, seq=i))
    ls.add(vote("slow", 0.0, 1.0, arrival=0, life=10, seq=3))
    live = ls.live(5)
    assert len(live) == 4
    assert weighted(live, ctx(5)).value == 0.75


def test_consume_once_uses_each_vote_at_the_next_tick_only() -> None:
    ls = LiveSet(supersede=False, consume_once=True)
    ls.add(vote("a", 1.0, 1.0, arrival=0, life=10**9, seq=0))
    ls.add(vote("a", 2.0, 1.0, arrival=1, life=10**9, seq=1))
    assert [v.value for v in ls.live(1)] == [1.0, 2.0]
    assert ls.live(2) == []


@settings(max_examples=200)
@given(
    st.permutations(list(range(6))), st.lists(st.tuples(values, pos_prio), min_size=6, max_size=6)
)
def test_the_same_live_set_gives_the_same_bits_whatever_the_insertion_order(
    order: list[int], vp: list[tuple[float, float]]
) -> None:
    votes = [vote(NAMES[i], x, p, seq=i) for i, (x, p) in enumerate(vp)]
    a, b = LiveSet(), LiveSet()
    a.extend(votes)
    b.extend(votes[i] for i in order)
    fa, fb = weighted(a.live(0), ctx()), weighted(b.live(0), ctx())
    assert fa.value is not None and fb.value is not None
    assert math.copysign(1, fa.value) == math.copysign(1, fb.value)
    assert fa.value.hex() == fb.value.hex()


def test_no_live_vote_is_idle_and_the_idle_rule_decides() -> None:
    idle = weighted([], ctx())
    assert idle.mode is Mode.IDLE and idle.value is None
    assert finish(idle, -1, 1, Idle.fixed(0.0), 0.7) == (0.0, Mode.IDLE, None, False)
    assert finish(idle, -1, 1, Idle.hold(0.2), 0.7) == (0.7, Mode.IDLE, None, False)
    assert finish(idle, -1, 1, Idle.hold(0.2), None) == (0.2, Mode.IDLE, None, False)


@given(values, st.floats(-10, 10), st.floats(0, 10))
def test_the_clamp_bounds_the_output_and_says_so(x: float, lo: float, width: float) -> None:
    hi = lo + width
    fused = weighted([vote("a", x, 1.0)], ctx())
    value, _, _, clamped = finish(fused, lo, hi, Idle.hold(), None)
    assert lo <= value <= hi
    assert clamped == (not lo <= x <= hi)
