"""Event-driven effectors: no period, a tick at each instant a vote arrives, no output when
the policy is idle; the policy sees the arriving vote (``ctx.trigger``), the effector's
sensors (``ctx.readings``), its parameters and the behaviors' ranks; replay at the logged
ticks gives the live bits, as for periodic effectors."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import polars as pl
import pytest

from bbs_replay import Agent, Ballot, Behavior, Effector, MemorySink, Sensor, millis, seconds
from bbs_replay.components import FieldType
from bbs_replay.errors import ConfigError
from bbs_replay.fusion import FuseContext
from bbs_replay.replay import compare, replay_log
from bbs_replay.runlog import from_memory
from bbs_replay.vote import Vote
from recorders.reader import load
from recorders.recorder import McapRecorder


class Pulse(Behavior):
    """Votes ``value`` with ``priority`` for 300 ms at each step."""

    def __init__(self, name: str, period_ns: int, value: float, priority: float, **kw: Any):
        super().__init__(name, period_ns, **kw)
        self.value, self.priority = value, priority

    def step(self, t_ns: int, readings: Mapping[str, Any]) -> list[Ballot]:
        return [Ballot("cmd", self.value, self.priority, millis(300))]


class Stop(Sensor):
    """A lock that is engaged from 2 s to 3 s."""

    fields: ClassVar[Mapping[str, FieldType]] = {"data": "bool"}

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        return {"data": seconds(2) <= t_ns < seconds(3)}


def agent(policy: str = "twist_mux") -> Agent:
    params = {
        "twist_mux": {
            "inputs": [{"behavior": "slow", "priority": 10, "timeout_ns": millis(300)},
                       {"behavior": "fast", "priority": 20, "timeout_ns": millis(300)}],
            "locks": [{"sensor": "stop", "priority": 50, "timeout_ns": 0}],
        }
    }  # fmt: skip
    a = Agent(p_max=255.0, policy=policy, policy_config=params)
    a.add(
        Stop("stop", millis(100)),
        Pulse("slow", millis(170), 1.0, 10.0, rank=0),
        Pulse("fast", millis(70), 2.0, 20.0, phase_ns=seconds(1), latency_ns=millis(3), rank=1),
        Effector("cmd", None, sensors=["stop"]),
    )
    return a


def test_an_event_driven_effector_ticks_only_on_arrivals_and_not_when_idle() -> None:
    sink = MemorySink()
    agent().run(seconds(4), seed=1, sinks=[sink])
    arrivals = {v.arrival_ns for v in sink.votes}
    ticks = [o.t_ns for o in sink.outputs]
    assert ticks and set(ticks) <= arrivals and len(ticks) == len(set(ticks))
    # fast (20) wins from 1 s: slow's arrivals are then not published; the lock (50)
    # masks both from 2 s to 3 s: nothing is published there
    assert all(o.value == 2.0 for o in sink.outputs if seconds(1) + millis(3) <= o.t_ns)
    assert not [t for t in ticks if seconds(2) <= t < seconds(3)]
    assert sink.run is not None
    eff = next(c for c in sink.run.agent["components"] if c["name"] == "cmd")
    assert eff["trigger"] == "arrival" and eff["period_ns"] == 0 and eff["sensors"] == ["stop"]
    assert sink.run.agent["policy_config"]["twist_mux"]["locks"][0]["sensor"] == "stop"


@pytest.mark.parametrize("policy", ["twist_mux", "weighted", "priority_wta"])
def test_replay_of_an_event_driven_log_gives_the_live_bits(tmp_path: Path, policy: str) -> None:
    path = tmp_path / "run.mcap"
    sink = MemorySink()
    agent(policy).run(seconds(4), seed=2, sinks=[sink, McapRecorder(path)])
    for log in (from_memory(sink), load(path)):
        assert log.config.effectors["cmd"].event_driven
        assert log.config.ranks() == {"slow": 0, "fast": 1}
        rep = replay_log(log, policy)["cmd"]
        live = log.outputs.filter(pl.col("effector") == "cmd")
        row = compare(live, rep, event_driven=True)
        assert row["frac_changed"] == 0.0 and row["matches_live"], policy
        at = replay_log(log, policy, ticks="arrivals")["cmd"]
        row = compare(live, at, ticks_from="arrivals", event_driven=True)
        assert row["matches_live"], policy


def test_the_policy_sees_the_trigger_readings_params_and_ranks() -> None:
    seen: list[FuseContext] = []

    def spy(live: Sequence[Vote], ctx: FuseContext) -> float | None:
        seen.append(
            FuseContext(ctx.t_ns, ctx.p_max, ctx.effector, trigger=ctx.trigger,
                        readings=dict(ctx.readings), config=ctx.config, ranks=ctx.ranks)
        )  # fmt: skip
        return live[-1].value if live else None

    from bbs_replay.policies import Policy

    a = agent()
    a.policy = Policy("spy_ctx", spy, "test spy")  # not registered: the test leaves no trace
    a.policy_config["spy_ctx"] = {"k": 1}
    a.run(seconds(1), seed=0)
    assert seen and all(c.trigger is not None and c.trigger.arrival_ns == c.t_ns for c in seen)
    assert all(set(c.readings) == {"stop"} for c in seen)
    assert seen[0].config == {"k": 1} and seen[0].ranks == {"slow": 0, "fast": 1}


def test_an_event_driven_effector_has_no_period_phase_or_jitter() -> None:
    with pytest.raises(ConfigError, match="event-driven"):
        Effector("cmd", None, phase_ns=5)
    with pytest.raises(ConfigError, match="unknown sensor"):
        Agent().add(Effector("cmd", None, sensors=["nope"])).run(seconds(1))


def test_a_real_time_run_refuses_an_event_driven_effector() -> None:
    from bbs_replay.realtime import RealTimeRunner

    with pytest.raises(ConfigError, match="event-driven"):
        RealTimeRunner(agent())
