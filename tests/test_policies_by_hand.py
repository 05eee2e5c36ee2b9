"""Each built-in policy on a hand-made vote stream whose answer is computed by hand.

The stream (one effector, p_max 10, ticks every 100 ms, lifetimes in ms):

    behavior  arrival  value  prio  lifetime
    fast      0        1.0    1     300      (fast votes every 100 ms, same value)
    fast      100      1.0    1     300
    fast      200      1.0    1     300
    slow      0        4.0    2     1000
    idle      0        9.0    0     1000
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bbs_replay import FuseContext, Idle, Mode, Vote, get_policy
from bbs_replay.replay import replay_effector
from bbs_replay.runlog import EffectorSpec, votes_frame

MS = 1_000_000
P_MAX = 10.0


def v(b: str, arrival_ms: int, x: float, p: float, life_ms: int, seq: int) -> Vote:
    return Vote(b, "e", x, p, life_ms * MS, arrival_ms * MS, arrival_ms * MS, seq)


STREAM = [
    v("fast", 0, 1.0, 1, 300, 0),
    v("slow", 0, 4.0, 2, 1000, 1),
    v("idle", 0, 9.0, 0, 1000, 2),
    v("fast", 100, 1.0, 1, 300, 3),
    v("fast", 200, 1.0, 1, 300, 4),
]
TICKS = np.array([0, 100, 200, 300, 600, 1000, 1100]) * MS
SPEC = EffectorSpec("e", -100.0, 100.0, Idle.hold(0.0))


def replay(
    policy: str, stream: list[Vote] = STREAM, ticks: np.ndarray = TICKS, spec: EffectorSpec = SPEC
):
    return replay_effector(
        _frame(stream), ticks, spec, get_policy(policy), p_max=P_MAX, supersede=True
    )


def values(policy: str) -> list[float]:
    return replay(policy).value.tolist()


def test_weighted() -> None:
    # t<=500: one slot each: (1*1 + 2*4)/3 = 3; at 600 fast expired (200+300): slow alone 4
    # at 1000 only... slow expired at 1000 and idle too: IDLE holds 4.0
    assert values("weighted") == [3.0, 3.0, 3.0, 3.0, 4.0, 4.0, 4.0]
    assert replay("weighted").mode.tolist()[-2:] == [Mode.IDLE, Mode.IDLE]


def test_weighted_accumulate_counts_every_live_fast_vote() -> None:
    # t=0: fast(1) + slow  -> (1+8)/3 = 3;  t=100: two fast votes -> (2+8)/4 = 2.5
    # t=200: three fast -> (3+8)/5 = 2.2;  t=300: fast@100,@200 live -> (2+8)/4 = 2.5
    # t=600: none of fast -> 4.0
    assert values("weighted_accumulate")[:5] == [3.0, 2.5, 11 / 5, 2.5, 4.0]


def test_consume_once_uses_each_vote_once() -> None:
    # t=0: all three arrive: (1 + 8)/3 = 3 (idle's 0-prio ignored); t=100: fast alone 1;
    # t=200: fast alone 1; then nothing arrives: IDLE holds 1.0
    assert values("consume_once") == [3.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    assert replay("consume_once").mode.tolist()[3:] == [Mode.IDLE] * 4


def test_plain_mean_ignores_priorities() -> None:
    # t=0..300: (1 + 4 + 9)/3; t=600: (4 + 9)/2
    assert values("plain_mean")[:5] == [14 / 3] * 4 + [6.5]


def test_priority_wta_takes_the_highest_priority() -> None:
    assert values("priority_wta")[:5] == [4.0] * 5
    assert replay("priority_wta").winner[:5] == ["slow"] * 5


def test_wta_incumbent_keeps_its_winner_until_higher_priority() -> None:
    stream = [
        v("a", 0, 1.0, 3, 250, 0),
        v("b", 0, 2.0, 3, 1000, 1),  # equal priority, later seq: b wins at t=0
        v("a", 100, 1.5, 3, 250, 2),  # a votes again: b keeps control (not strictly higher)
        v("c", 200, 5.0, 4, 100, 3),  # strictly higher: c takes over
    ]
    rep = replay("wta_incumbent", stream, np.array([0, 100, 200, 300, 400]) * MS)
    # t=300: c expired; b (2.0, still live) and a (1.5) tie at 3: the latest, a@100, wins;
    # t=400: a@100 expired at 350, b alone
    assert rep.value.tolist() == [2.0, 2.0, 5.0, 1.5, 2.0]
    assert rep.winner == ["b", "b", "c", "a", "b"]
    plain = replay("priority_wta", stream, np.array([0, 100, 200, 300, 400]) * MS)
    assert plain.value.tolist()[:2] == [2.0, 1.5]  # the plain WTA switches at t=100


def test_weighted_median() -> None:
    stream = [v("a", 0, 0.0, 1, 1000, 0), v("b", 0, 1.0, 1, 1000, 1),
              v("c", 0, 100.0, 1, 1000, 2)]  # fmt: skip
    # sorted values 0, 1, 100 with weights 1,1,1: half of 3 is 1.5, reached at value 1
    assert replay("weighted_median", stream, np.array([0])).value.tolist() == [1.0]
    heavy = [*stream[:2], v("c", 0, 100.0, 5, 1000, 2)]
    assert replay("weighted_median", heavy, np.array([0])).value.tolist() == [100.0]


def test_decay_weights_fall_exponentially_with_age() -> None:
    stream = [v("a", 0, 0.0, 1, 1000, 0), v("b", 500, 10.0, 1, 1000, 1)]
    # t=500: a at age 0.5 s weighs exp(-0.5/0.25), b fresh weighs 1
    out = replay("decay", stream, np.array([500]) * MS).value[0]
    assert out == pytest.approx(10 / (1 + math.exp(-2.0)), rel=1e-15)
    # the time constant is a parameter, recorded in the policy's name
    rep = replay("decay:tau=500ms", stream, np.array([500]) * MS)
    assert rep.policy == "decay:tau=0.5s"
    assert rep.value[0] == pytest.approx(10 / (1 + math.exp(-1.0)), rel=1e-15)


def test_rate_normalized_gives_each_behavior_its_priority() -> None:
    # t=200: three fast votes weigh 1/3 each (total 1), slow weighs 2: (1*1 + 4*2)/3 = 3
    rep = replay("rate_normalized")
    assert rep.value.tolist()[:4] == pytest.approx([3.0, 3.0, 3.0, 3.0], rel=1e-15)


def test_damn_picks_one_mode_not_the_mean() -> None:
    stream = [v("left", 0, -1.0, 1, 1000, 0), v("right", 0, 1.0, 1.2, 1000, 1)]
    spec = EffectorSpec("e", -2.0, 2.0, Idle.hold(0.0))
    rep = replay("damn", stream, np.array([0]), spec)
    # kernel sigma 0.4 over candidates -2..2 step 0.04: the heavier 'right' peak wins at 1.0
    assert rep.value[0] == pytest.approx(1.0, abs=1e-9)
    assert get_policy("weighted").fuse(stream, FuseContext(0, P_MAX, "e")).value == pytest.approx(
        (-1 + 1.2) / 2.2
    )


def test_the_override_and_zero_priority_rules_hold_in_the_derived_policies() -> None:
    stream = [v("a", 0, 1.0, 3, 1000, 0), v("boss", 0, -7.0, P_MAX, 1000, 1),
              v("z", 0, 3.0, 0, 1000, 2)]  # fmt: skip
    for name in ("weighted_median", "decay", "rate_normalized", "damn", "priority_wta"):
        rep = replay(name, stream, np.array([0]))
        assert rep.value.tolist() == [-7.0] and rep.winner == ["boss"], name
        assert rep.mode.tolist() == [Mode.OVERRIDE], name
    zeros = [v("z1", 0, 2.0, 0, 1000, 0), v("z2", 0, 4.0, 0, 1000, 1)]
    for name in ("weighted", "weighted_median", "decay", "rate_normalized"):
        rep = replay(name, zeros, np.array([0]))
        assert rep.mode.tolist() == [Mode.FALLBACK], name
        assert math.isclose(rep.value[0], 3.0), name


def _frame(stream: list[Vote]):
    return votes_frame({
        "effector": [x.effector for x in stream], "behavior": [x.behavior for x in stream],
        "arrival_ns": [x.arrival_ns for x in stream], "cast_ns": [x.cast_ns for x in stream],
        "value": [x.value for x in stream], "priority": [x.priority for x in stream],
        "lifetime_ns": [x.lifetime_ns for x in stream], "seq": [x.seq for x in stream],
    })  # fmt: skip
