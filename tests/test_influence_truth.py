"""Influence that says who steered, under every policy (issue 11): hand-computed answers."""

from __future__ import annotations

import pytest
from conftest import Fixed

from analyzers.influence import by_behavior, influence_rows
from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, hz, millis, seconds
from bbs_replay.runlog import RunLog, from_memory

P_MAX = 100.0


def run(*ballots: tuple[str, float, float], lo: float = -10.0, hi: float = 10.0) -> RunLog:
    """One behavior per ``(name, value, priority)``, all voting at 10 Hz from t=0 with 300 ms
    lifetimes, into one effector ticking at 10 Hz: every tick sees all of them."""
    agent = Agent(p_max=P_MAX)
    agent.add(*[Fixed(n, hz(10), [Ballot("out", x, p, millis(300))]) for n, x, p in ballots],
              Effector("out", hz(10), lo=lo, hi=hi, idle=Idle.fixed(0.0)))  # fmt: skip
    sink = MemorySink()
    agent.run(seconds(2), seed=0, sinks=[sink])
    return from_memory(sink)


def shares(log: RunLog, policy: str, key: str = "weight_share") -> dict[str, float]:
    rows = influence_rows(log, policy, shapley=False)
    return {b: v for (_e, b), v in by_behavior(rows, key).items()}


def test_the_weighted_median_of_three_equal_votes_is_the_middle_ones() -> None:
    log = run(("a", 1.0, 5.0), ("b", 2.0, 5.0), ("c", 7.0, 5.0))
    assert shares(log, "weighted_median") == {"a": 0.0, "b": 1.0, "c": 0.0}
    # the weighted mean shares the output by priority
    assert shares(log, "weighted") == pytest.approx({"a": 1 / 3, "b": 1 / 3, "c": 1 / 3})


def test_two_equal_votes_share_the_symmetric_median_half_each() -> None:
    log = run(("a", 1.0, 5.0), ("b", 3.0, 5.0))
    assert shares(log, "weighted_median") == {"a": 0.5, "b": 0.5}


@pytest.mark.parametrize(
    "policy",
    ["weighted", "weighted_accumulate", "consume_once", "rate_normalized", "priority_wta",
     "wta_incumbent", "weighted_median", "decay", "damn"],
)  # fmt: skip
def test_an_override_gives_the_overrider_1_and_the_overridden_0(policy: str) -> None:
    log = run(("boss", -1.0, P_MAX), ("go", 1.0, 5.0))
    s = shares(log, policy)
    assert s == {"boss": 1.0, "go": 0.0}
    assert shares(log, policy, "override_share") == {"boss": 1.0, "go": 0.0}


def test_a_zero_priority_vote_under_plain_mean_is_never_suppressed() -> None:
    log = run(("z", 0.0, 0.0), ("p", 1.0, 5.0))
    assert shares(log, "plain_mean", "suppressed_share") == {"p": 0.0, "z": 0.0}
    assert shares(log, "plain_mean") == {"p": 0.5, "z": 0.5}
    # under weighted the positive vote is live at every tick: z is ignored throughout
    assert shares(log, "weighted", "suppressed_share") == {"p": 0.0, "z": 1.0}


def test_damn_credits_the_mode_it_picked() -> None:
    # two opposed votes: damn picks the heavier one; its share is the kernel support there
    log = run(("left", -1.0, 1.0), ("right", 1.0, 1.2))
    s = shares(log, "damn")
    assert s["right"] > 0.99 and s["left"] < 0.01
    assert s["right"] + s["left"] == pytest.approx(1.0)


def test_winner_takes_all_credits_the_winner() -> None:
    log = run(("low", 1.0, 2.0), ("high", 3.0, 5.0))
    assert shares(log, "priority_wta") == {"high": 1.0, "low": 0.0}
