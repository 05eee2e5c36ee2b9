"""The runtime: scheduling, determinism, faults, on/off, refused votes, real time."""

from __future__ import annotations

import random
from typing import Any

import pytest
from conftest import Counter, Fixed, FromFunction

from bbs_replay import (
    Agent,
    Ballot,
    Effector,
    EventKind,
    Idle,
    MemorySink,
    Mode,
    hz,
    millis,
    seconds,
)
from bbs_replay.errors import ConfigError


def jittery_agent() -> Agent:
    def noisy(t: int, readings: Any) -> list[Ballot]:
        rng = random.Random(t)
        return [Ballot("speed", rng.uniform(-1, 3), rng.uniform(0, 10), millis(300))]

    agent = Agent()
    agent.add(
        Counter("count", hz(30), jitter_ns=millis(5)),
        FromFunction(
            "noisy", hz(13), noisy, sensors=["count"], jitter_ns=millis(20), latency_ns=millis(7)
        ),
        Fixed("slow", hz(1), [Ballot("speed", 1.0, 2.0, seconds(2))], phase_ns=millis(3)),
        Fixed("wander", hz(5), [Ballot("speed", 0.5, 0.0, millis(400))]),
        Effector("speed", hz(10), lo=0.0, hi=2.0, idle=Idle.fixed(0.0), jitter_ns=millis(2)),
    )
    return agent


def run(agent: Agent, seed: int, duration: float = 10.0) -> MemorySink:
    sink = MemorySink()
    agent.run(seconds(duration), seed=seed, sinks=[sink])
    return sink


def test_two_runs_with_the_same_seed_give_identical_event_streams() -> None:
    a, b = run(jittery_agent(), 7), run(jittery_agent(), 7)
    assert a.votes == b.votes and a.votes
    assert a.outputs == b.outputs and a.outputs
    assert [(r.sensor, r.t_ns, dict(r.data)) for r in a.readings] == [
        (r.sensor, r.t_ns, dict(r.data)) for r in b.readings
    ]
    assert a.events == b.events
    # and the same agent object run twice: setup() resets state
    agent = jittery_agent()
    assert run(agent, 7).outputs == run(agent, 7).outputs


def test_another_seed_changes_the_jittered_schedule() -> None:
    assert run(jittery_agent(), 1).votes != run(jittery_agent(), 2).votes


def test_seq_is_strictly_increasing_and_votes_come_in_arrival_order() -> None:
    sink = run(jittery_agent(), 3)
    seqs = [v.seq for v in sink.votes]
    assert seqs == sorted(set(seqs))
    arrivals = [v.arrival_ns for v in sink.votes]
    assert arrivals == sorted(arrivals)
    assert all(v.arrival_ns - v.cast_ns == millis(7) for v in sink.votes if v.behavior == "noisy")


def test_a_zero_latency_vote_counts_in_the_tick_of_the_same_instant() -> None:
    agent = Agent().add(
        Fixed("b", hz(10), [Ballot("speed", 2.0, 1.0, 1)]),  # lifetime 1 ns: this instant only
        Effector("speed", hz(10)),
    )
    sink = run(agent, 0, 1.0)
    assert all(o.mode is Mode.FUSED and o.value == 2.0 for o in sink.outputs)


def test_a_vote_with_latency_arrives_later() -> None:
    agent = Agent().add(
        Fixed("b", seconds(10), [Ballot("speed", 2.0, 1.0, seconds(10))], latency_ns=millis(150)),
        Effector("speed", hz(10), idle=Idle.fixed(-1.0)),
    )
    outs = run(agent, 0, 1.0).outputs
    assert [o.value for o in outs[:3]] == [-1.0, -1.0, 2.0]
    assert outs[2].t_ns == millis(200)


def test_a_behavior_that_raises_does_not_stop_the_others() -> None:
    def boom(t: int, readings: Any) -> list[Ballot]:
        if t >= seconds(1):
            raise RuntimeError("sensor glitch")
        return [Ballot("speed", 5.0, 1.0, millis(200))]

    agent = Agent().add(
        FromFunction("flaky", hz(10), boom),
        Fixed("steady", hz(10), [Ballot("speed", 1.0, 1.0, millis(200))]),
        Effector("speed", hz(10)),
    )
    sink = run(agent, 0, 3.0)
    faults = [e for e in sink.events if e.kind == EventKind.FAULT]
    assert len(faults) == 1
    assert faults[0].component == "flaky" and "sensor glitch" in faults[0].detail
    assert any(e.kind == EventKind.DISABLED and e.component == "flaky" for e in sink.events)
    late = [o for o in sink.outputs if o.t_ns >= seconds(1.5)]
    assert late and all(o.value == 1.0 for o in late)
    assert sink.summary is not None and sink.summary.faults == {"flaky": 1}


def test_a_behavior_configured_to_restart_is_restarted_then_disabled() -> None:
    calls = []

    def always_fails(t: int, readings: Any) -> None:
        calls.append(t)
        raise ValueError("nope")

    agent = Agent().add(
        FromFunction("bad", hz(10), always_fails, on_fault="restart", max_restarts=2),
        Effector("speed", hz(10)),
    )
    sink = run(agent, 0, 2.0)
    kinds = [e.kind for e in sink.events if e.component == "bad"]
    assert kinds == ["fault", "restarted", "fault", "restarted", "fault", "disabled"]
    assert len(calls) == 3


def test_switching_a_behavior_off_removes_its_votes_once_they_expire() -> None:
    agent = Agent().add(
        Fixed("push", hz(10), [Ballot("speed", 3.0, 1.0, millis(500))]),
        Effector("speed", hz(20), idle=Idle.fixed(0.0)),
    )
    sink = MemorySink()
    agent.run(seconds(3), sinks=[sink], schedule=[(seconds(1), "disable", "push")])
    last_vote = max(v.arrival_ns for v in sink.votes)
    assert last_vote < seconds(1)
    by_t = {o.t_ns: o for o in sink.outputs}
    assert by_t[last_vote + millis(450)].value == 3.0  # still live
    assert by_t[last_vote + millis(500)].mode is Mode.IDLE  # expired at arrival + lifetime
    assert [e.kind for e in sink.events if e.component == "push"] == ["disabled"]


def test_enable_and_disable_from_a_world_during_the_run() -> None:
    agent = Agent().add(
        Fixed("dock", hz(10), [Ballot("speed", 0.2, 1.0, millis(150))], enabled=False),
        Effector("speed", hz(10), idle=Idle.fixed(0.0)),
    )

    class Gate:
        def step(self, t_ns: int, dt_ns: int) -> None:
            if t_ns == seconds(1):
                agent.enable("dock")

    sink = MemorySink()
    agent.run(seconds(2), sinks=[sink], world=Gate())
    assert min(v.arrival_ns for v in sink.votes) == seconds(1)
    assert any(e.kind == "enabled" and e.component == "dock" for e in sink.events)


@pytest.mark.parametrize(
    ("ballot", "field", "words"),
    [
        (Ballot("speed", float("nan"), 1.0, 10), "value", "finite"),
        (Ballot("speed", float("inf"), 1.0, 10), "value", "finite"),
        (Ballot("speed", 1.0, 1.0, 0), "lifetime_ns", "> 0"),
        (Ballot("speed", 1.0, 1.0, -5), "lifetime_ns", "> 0"),
        (Ballot("speed", 1.0, 1.0, 0.5), "lifetime_ns", "int"),  # type: ignore[arg-type]
        (Ballot("speed", 1.0, -0.1, 10), "priority", "[0, 100]"),
        (Ballot("speed", 1.0, 100.5, 10), "priority", "[0, 100]"),
        (Ballot("speed", 1.0, float("nan"), 10), "priority", "[0, 100]"),
        (Ballot("rudder", 1.0, 1.0, 10), "effector", "unknown"),
    ],
)
def test_invalid_votes_are_refused_with_a_clear_message(
    ballot: Ballot, field: str, words: str
) -> None:
    agent = Agent().add(
        Fixed("bad", hz(10), [ballot]),
        Fixed("good", hz(10), [Ballot("speed", 1.0, 1.0, millis(100))]),
        Effector("speed", hz(10)),
    )
    sink = run(agent, 0, 1.0)
    refused = [e for e in sink.events if e.kind == EventKind.REFUSED_VOTE]
    assert len(refused) == 10
    assert refused[0].component == "bad"
    assert refused[0].detail.startswith(field) and words in refused[0].detail
    assert all(v.behavior == "good" for v in sink.votes)
    assert all(o.value == 1.0 for o in sink.outputs)
    assert sink.summary is not None and sink.summary.refused == {"bad": 10}


def test_max_priority_override_in_a_live_run() -> None:
    agent = Agent(p_max=10.0).add(
        Fixed("normal", hz(10), [Ballot("speed", 1.0, 9.0, millis(200))]),
        Fixed("panic", hz(10), [Ballot("speed", -1.0, 10.0, millis(200))], phase_ns=millis(50)),
        Effector("speed", hz(10), phase_ns=millis(60)),
    )
    outs = run(agent, 0, 1.0).outputs
    assert all(o.mode is Mode.OVERRIDE and o.winner == "panic" and o.value == -1.0 for o in outs)


def test_clamping_is_recorded() -> None:
    agent = Agent().add(
        Fixed("b", hz(10), [Ballot("speed", 9.0, 1.0, millis(200))]),
        Effector("speed", hz(10), lo=0.0, hi=2.0),
    )
    outs = run(agent, 0, 0.5).outputs
    assert all(o.value == 2.0 and o.clamped for o in outs)


def test_the_real_time_clock_runs_in_wall_time() -> None:
    import time

    agent = Agent().add(
        Fixed("b", hz(20), [Ballot("speed", 1.0, 1.0, millis(100))]),
        Effector("speed", hz(20)),
    )
    sink = MemorySink()
    t0 = time.time_ns()
    agent.run(millis(300), sinks=[sink], clock="wall")
    elapsed = time.time_ns() - t0
    assert elapsed >= millis(250)
    assert sink.outputs[0].t_ns >= t0  # epoch nanoseconds
    assert len(sink.outputs) == 6


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: Effector("Speed", hz(10)), "must match"),
        (lambda: Effector("speed", 0), "period_ns"),
        (lambda: Effector("speed", hz(10), jitter_ns=hz(10)), "jitter_ns"),
        (lambda: Effector("speed", hz(10), lo=1, hi=0), "lo"),
        (lambda: Agent(p_max=float("nan")), "p_max"),
        (lambda: Agent().add(Effector("a", 10), Effector("a", 10)), "duplicate"),
        (lambda: Agent(policy="nope"), "unknown policy 'nope'"),
    ],
)
def test_bad_configuration_is_refused(make: Any, words: str) -> None:
    with pytest.raises(ConfigError if "policy" not in words else Exception, match=words):
        make()


def test_a_behavior_using_an_unknown_sensor_is_refused_at_run() -> None:
    agent = Agent().add(Fixed("b", hz(1), [], sensors=["gps"]), Effector("speed", hz(1)))
    with pytest.raises(ConfigError, match="gps"):
        agent.run(seconds(1))


def test_the_sink_is_finished_even_when_the_run_is_interrupted() -> None:
    def interrupt(t: int, readings: Any) -> None:
        if t >= seconds(1):
            raise KeyboardInterrupt

    class Stopper:
        def step(self, t_ns: int, dt_ns: int) -> None:
            interrupt(t_ns, None)

    agent = Agent().add(
        Fixed("b", hz(10), [Ballot("speed", 1.0, 1.0, 10)]), Effector("speed", hz(10))
    )
    sink = MemorySink()
    with pytest.raises(KeyboardInterrupt):
        agent.run(seconds(5), sinks=[sink], world=Stopper())
    assert sink.summary is not None and sink.summary.interrupted
    assert sink.summary.end_ns == seconds(1)


def test_every_sink_is_finished_when_one_sink_fails_to_start() -> None:
    from bbs_replay import BaseSink

    class Broken(BaseSink):
        def start(self, run: Any) -> None:
            raise OSError("disk full")

    good = MemorySink()
    agent = Agent().add(Effector("speed", hz(10)))
    with pytest.raises(OSError, match="disk full"):
        agent.run(seconds(1), sinks=[good, Broken()])
    assert good.summary is not None and good.summary.interrupted
