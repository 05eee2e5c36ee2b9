"""The ``twist_mux`` policy is twist_mux, point by point: twist_mux's own system-test cases,
each rule of its source, and random message streams, against the reference model
(``fixtures/ros2/twist_mux_model.py``), through ``bbs import`` and a replay at arrivals."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ros2_support import (
    MS,
    SYSTEM_CONFIG,
    SYSTEM_INPUTS,
    SYSTEM_LOCKS,
    S,
    model,
    twist,
    write_bag,
)

from bbs_replay.policies.twist_mux import mux_expired, mux_lifetime_ns
from bbs_replay.replay import replay_log
from recorders.reader import load
from recorders.ros2 import import_bag

T0 = 1_000 * S  # sim-time bags start at 1000 s (stamps far from ROS time 0)
_count = itertools.count()


def mux(tmp_path: Path, msgs: list[tuple[int, str, Any]], config: str = SYSTEM_CONFIG,
        ticks: str = "arrivals") -> list[tuple[int, tuple[float, float]]]:  # fmt: skip
    """Import a bag of ``msgs`` under ``config`` and replay it under twist_mux: its
    publications as ``(t_ns, (linear.x, angular.z))``."""
    k = next(_count)
    cfg = tmp_path / f"mux{k}.yaml"
    cfg.write_text(config)
    bag = write_bag(tmp_path / f"bag{k}", msgs)
    out = tmp_path / f"run{k}.mcap"
    import_bag(bag, cfg, out)
    log = load(out)
    if log.votes.height == 0:
        return []
    rep = replay_log(log, "twist_mux", ticks=ticks)
    first = next(iter(rep.values()))
    keep = first.mode != 4
    lx = rep["linear_x"].value[keep] if "linear_x" in rep else [0.0] * int(keep.sum())
    az = rep["angular_z"].value[keep] if "angular_z" in rep else [0.0] * int(keep.sum())
    return [(int(t), (float(x), float(r)))
            for t, x, r in zip(first.t_ns[keep].tolist(), lx, az, strict=True)]  # fmt: skip


def reference(msgs: list[tuple[int, str, Any]], inputs: Any = SYSTEM_INPUTS,
              locks: Any = SYSTEM_LOCKS) -> list[tuple[int, tuple[float, float]]]:  # fmt: skip
    return [(t, (v[0], v[5])) for t, v in model(inputs, locks, msgs)]


def every(topic: str, value: Any, start_s: float, stop_s: float, hz: float) -> list[Any]:
    n = round((stop_s - start_s) * hz)
    return [(T0 + round((start_s + k / hz) * S), topic, value) for k in range(n + 1)]


# the lock_1 heartbeat the system test publishes at 20 Hz (false), so the 255 lock is open
HEARTBEAT = every("/lock_1", False, 0.0, 6.0, 20)


# --------------------------------------------------------------------------- system tests


def test_empty_no_input_gives_no_output(tmp_path: Path) -> None:
    assert mux(tmp_path, HEARTBEAT) == []


def test_basic_one_input_is_published(tmp_path: Path) -> None:
    msgs = HEARTBEAT + every("/vel_1", twist(2.0), 0.5, 1.5, 5)
    got = mux(tmp_path, msgs)
    assert got == reference(msgs)
    assert [v for _, v in got] == [(2.0, 0.0)] * 6


def test_basic_with_priorities_higher_takes_over_and_lower_resumes_after_timeout(
    tmp_path: Path,
) -> None:
    t1, t2 = twist(2.0), twist(0.0, 1.0)
    msgs = HEARTBEAT + every("/vel_1", t1, 0.5, 3.0, 5) + every("/vel_3", t2, 1.05, 1.95, 10)
    got = mux(tmp_path, msgs)
    assert got == reference(msgs)
    values = [v for _, v in got]
    first_t2 = values.index((0.0, 1.0))
    assert set(values[:first_t2]) == {(2.0, 0.0)}
    # input3 (priority 10) takes over: input1 is not published while input3 is live
    during = [v for t, v in got if T0 + 1.05 * S <= t <= T0 + 1.95 * S]
    assert set(during) == {(0.0, 1.0)}
    # input3 stops at 1.95 s, times out at 2.25 s; input1 is published again at 2.3 s
    # (its next message), not at 2.25 s
    after = [t for t, v in got if t > T0 + 1.95 * S]
    assert after[0] == T0 + round(2.3 * S)


def test_a_lock_masks_lower_inputs_but_not_its_own_priority(tmp_path: Path) -> None:
    msgs = HEARTBEAT + every("/vel_1", twist(2.0), 0.5, 3.0, 10) + every(
        "/vel_3", twist(0.0, 1.0), 0.55, 3.0, 10
    ) + [(T0 + 1 * S, "/lock_2", True), (T0 + 2 * S, "/lock_2", False)]  # fmt: skip
    got = mux(tmp_path, msgs)
    assert got == reference(msgs)
    # lock_2 (priority 10) masks input1 (5), not input3 (10: masked only below the lock)
    assert all(v == (0.0, 1.0) for t, v in got if t >= T0 + 0.55 * S)


def test_a_heartbeat_lock_engages_when_its_publisher_goes_silent(tmp_path: Path) -> None:
    beats = every("/lock_1", False, 0.0, 1.0, 20) + every("/lock_1", False, 2.0, 4.0, 20)
    msgs = beats + every("/vel_3", twist(0.0, 1.0), 0.05, 4.0, 10)
    got = mux(tmp_path, msgs)
    assert got == reference(msgs)
    times = [t for t, _ in got]
    # silent after 1.0 s: engaged from 1.5 s until the beat at 2.0 s
    assert not [t for t in times if T0 + 1.5 * S < t < T0 + 2 * S]
    assert T0 + 1.45 * S in times and T0 + 2.05 * S in times


def test_a_heartbeat_lock_is_engaged_before_its_first_message(tmp_path: Path) -> None:
    msgs = every("/vel_3", twist(0.0, 1.0), 0.05, 1.0, 10) + every("/lock_1", False, 0.5, 1.0, 20)
    got = mux(tmp_path, msgs)
    assert got == reference(msgs)
    assert got[0][0] == T0 + round(0.55 * S)  # nothing until the lock's first heartbeat


# --------------------------------------------------------------------------- each rule


def test_the_timeout_is_closed_live_at_exactly_its_timeout(tmp_path: Path) -> None:
    msgs = [
        *HEARTBEAT,
        (T0 + 1 * S, "/vel_3", twist(0.0, 1.0)),
        (T0 + 1 * S + 300 * MS, "/vel_1", twist(2.0)),  # input3 is still live: not published
        (T0 + 1 * S + 300 * MS + 1, "/vel_1", twist(3.0)),  # 1 ns later it has timed out
    ]
    got = mux(tmp_path, msgs)
    assert got == reference(msgs)
    assert got == [(T0 + 1 * S, (0.0, 1.0)), (T0 + S + 300 * MS + 1, (3.0, 0.0))]


def test_timeout_zero_never_expires(tmp_path: Path) -> None:
    config = SYSTEM_CONFIG.replace("priority: 1\n", "priority: 50\n")  # input2: 50, timeout 0
    inputs = [SYSTEM_INPUTS[0], ("input2", "/vel_2", 0, 50), SYSTEM_INPUTS[2]]
    later = every("/vel_3", twist(0.0, 1.0), 2.0, 5.0, 10)
    msgs = [*HEARTBEAT, (T0 + 1 * S, "/vel_2", twist(0.5)), *later]
    got = mux(tmp_path, msgs, config)
    assert got == reference(msgs, inputs)
    assert got == [(T0 + 1 * S, (0.5, 0.0))]  # input2 keeps priority 50 for ever


def test_a_never_received_timeout_zero_input_blocks_lower_ones(tmp_path: Path) -> None:
    config = SYSTEM_CONFIG.replace("priority: 1\n", "priority: 50\n")
    inputs = [SYSTEM_INPUTS[0], ("input2", "/vel_2", 0, 50), SYSTEM_INPUTS[2]]
    msgs = HEARTBEAT + every("/vel_3", twist(0.0, 1.0), 1.0, 2.0, 10)
    got = mux(tmp_path, msgs, config)
    assert got == reference(msgs, inputs) == []  # twist_mux's stamp 0 never expires


def test_priority_zero_is_never_published(tmp_path: Path) -> None:
    config = SYSTEM_CONFIG.replace("priority: 5\n", "priority: 0\n")
    msgs = HEARTBEAT + every("/vel_1", twist(2.0), 0.5, 1.5, 5)
    assert mux(tmp_path, msgs, config) == []


TIE = """\
twist_mux:
  ros__parameters:
    topics:
      zulu: {topic: vel_z, timeout: 0.5, priority: 10}
      alpha: {topic: vel_a, timeout: 0.5, priority: 10}
"""
TIE_ROS1 = """\
topics:
  - {name: zulu, topic: vel_z, timeout: 0.5, priority: 10}
  - {name: alpha, topic: vel_a, timeout: 0.5, priority: 10}
"""


@pytest.mark.parametrize(("config", "first"), [(TIE, "alpha"), (TIE_ROS1, "zulu")],
                         ids=["ros2-sorted-names", "ros1-list-order"])  # fmt: skip
def test_ties_go_to_the_first_in_config_order(tmp_path: Path, config: str, first: str) -> None:
    msgs = every("/vel_z", twist(1.0), 0.0, 1.0, 10) + every("/vel_a", twist(2.0), 0.05, 1.0, 10)
    got = mux(tmp_path, msgs, config)
    order = [("zulu", "/vel_z", 500 * MS, 10), ("alpha", "/vel_a", 500 * MS, 10)]
    if first == "alpha":
        order.reverse()
    assert got == reference(msgs, order, [])
    winner = (2.0, 0.0) if first == "alpha" else (1.0, 0.0)
    assert {v for t, v in got if t > T0 + 0.05 * S} == {winner}


def test_at_periodic_ticks_the_policy_gives_what_the_mux_would_forward(tmp_path: Path) -> None:
    msgs = HEARTBEAT + every("/vel_1", twist(2.0), 0.5, 1.5, 5)
    got = mux(tmp_path, msgs, ticks=100 * MS)  # type: ignore[arg-type]
    assert got and {v for _, v in got} == {(2.0, 0.0)}
    sent = [m[0] for m in msgs if m[1] == "/vel_1"]
    ticks = range(T0, T0 + 6 * S + 1, 100 * MS)
    live = [t for t in ticks if any(s <= t and not mux_expired(t, s, 700 * MS) for s in sent)]
    assert [t for t, _ in got] == live  # from 0.5 s until input1 times out after 1.5 s


# --------------------------------------------------------------------------- arithmetic


def test_lifetimes_follow_twist_muxs_double_arithmetic() -> None:
    assert mux_lifetime_ns(T0, 300 * MS, 2**62) == 300 * MS + 1  # exact near zero
    epoch = 1_700_000_000_123_456_789
    life = mux_lifetime_ns(epoch, 500 * MS, 2**62)
    assert not mux_expired(epoch + life - 1, epoch, 500 * MS)
    assert mux_expired(epoch + life, epoch, 500 * MS)
    assert life != 500 * MS + 1  # seconds as doubles round at epoch times
    assert mux_lifetime_ns(epoch, 0, 2**62) == 2**62


# --------------------------------------------------------------------------- random streams

TOPICS = ["/vel_1", "/vel_2", "/vel_3", "/lock_1", "/lock_2"]


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(
    st.lists(
        st.tuples(st.integers(0, 3000), st.sampled_from(TOPICS), st.integers(0, 3)),
        min_size=1,
        max_size=40,
    )
)
def test_random_streams_replay_as_the_reference_model(
    tmp_path: Path, events: list[tuple[int, str, int]]
) -> None:
    """Messages at ms steps (so arrivals often hit a timeout exactly), random locks."""
    msgs: list[tuple[int, str, Any]] = []
    seen = set()
    for ms, topic, k in events:
        t = T0 + ms * MS
        if (t, topic) in seen:
            continue
        seen.add((t, topic))
        payload: Any = bool(k % 2) if topic.startswith("/lock") else twist(float(k + 1), -k)
        msgs.append((t, topic, payload))
    # one message per instant (twist_mux handles same-instant callbacks one by one)
    instants: dict[int, tuple[int, str, Any]] = {}
    for m in msgs:
        instants.setdefault(m[0], m)
    msgs = list(instants.values())
    if not any(m[1].startswith("/vel") for m in msgs):
        return
    assert mux(tmp_path, msgs) == reference(msgs)

