"""User code never stops a run: whatever a sensor, behavior, effector callback or policy
returns or raises is that component's fault (or a policy error on that tick), counted, logged
as an event, and the rest of the agent goes on (docs/runtime.md, issue 15)."""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest
from conftest import Counter, Fixed, FromFunction

from bbs_replay import (
    Agent,
    Ballot,
    Effector,
    Fusion,
    Idle,
    MemorySink,
    Mode,
    Sensor,
    check_ballot,
    hz,
    register,
    seconds,
)
from bbs_replay.policies import Policy
from recorders.reader import load
from recorders.recorder import McapRecorder


class Stop(BaseException):
    """A BaseException a user's code raises (not Exception)."""


def _run(agent: Agent, tmp_path: Path, duration_s: float = 2.0) -> tuple[MemorySink, Any]:
    mem = MemorySink()
    path = tmp_path / "run.mcap"
    summary = agent.run(seconds(duration_s), seed=1, sinks=[mem, McapRecorder(path)])
    log = load(path)
    assert not log.recovered and not summary.interrupted
    return mem, log


def _agent(*extra: Any, policy: str = "weighted", on_output: Any = None) -> Agent:
    agent = Agent(policy=policy)
    agent.add(
        Counter("count", hz(10)),
        Fixed("steady", hz(10), [Ballot("speed", 1.0, 1.0, seconds(0.5))]),
        Effector("speed", hz(10), lo=-5, hi=5, idle=Idle.fixed(0.0), on_output=on_output),
        *extra,
    )
    return agent


def _faults(mem: MemorySink, name: str) -> list[str]:
    return [e.detail for e in mem.events if e.kind == "fault" and e.component == name]


class Returns(Sensor):
    fields: Mapping[str, Any] = {"x": "double", "n": "int64", "names": "repeated string"}

    def __init__(self, name: str, value: Any) -> None:
        super().__init__(name, hz(10))
        self.value = value

    def sample(self, t_ns: int) -> Any:
        return self.value


@pytest.mark.parametrize(
    ("value", "word"),
    [
        ("x", "must be a mapping"),
        (None, "must be a mapping"),
        ({"x": 1.0, "extra": 2}, "does not declare"),
        ({"x": "1.0"}, "must be double"),
        ({"n": 2**64}, "must be int64"),
        ({"x": 10**400}, "must be double"),
        ({"names": ["a", 3]}, "holds int"),
        ({"names": "abc"}, "must be a list"),
        ({"names": ["\ud800"]}, "holds str"),
    ],
    ids=["str", "none", "extra-field", "str-for-double", "int-overflow", "huge-int", "list-item",
         "str-for-list", "surrogate"],
)  # fmt: skip
def test_a_sensor_returning_a_bad_reading_is_a_fault(tmp_path: Path, value: Any, word: str) -> None:
    mem, log = _run(_agent(Returns("bad", value)), tmp_path)
    faults = _faults(mem, "bad")
    assert len(faults) == 20 and word in faults[0]
    assert mem.summary is not None and mem.summary.faults == {"bad": 20}
    assert "bad" not in log.readings and log.readings["count"].height == 20
    assert log.outputs.height == 20


@pytest.mark.parametrize(
    ("ballot", "field"),
    [
        (Ballot("speed", 10**400, 1.0, seconds(1)), "value"),
        (Ballot("speed", 1.0, 10**400, seconds(1)), "priority"),
        (Ballot(["speed"], 1.0, 1.0, seconds(1)), "effector"),  # type: ignore[arg-type]
        (Ballot("speed", 1.0, 1.0, 10**30), "lifetime_ns"),
        (Ballot("speed", 1.0, 1.0, 2**62 + 1), "lifetime_ns"),
    ],
    ids=["huge-value", "huge-priority", "unhashable-effector", "lifetime-1e30", "lifetime-2^62+1"],
)
def test_a_ballot_the_log_cannot_hold_is_refused(
    tmp_path: Path, ballot: Ballot, field: str
) -> None:
    assert check_ballot(ballot, 100.0, {"speed"}) is not None
    mem, log = _run(_agent(Fixed("bad", hz(5), [ballot])), tmp_path)
    refused = [e.detail for e in mem.events if e.kind == "refused_vote"]
    assert len(refused) == 10 and refused[0].startswith(field)
    assert mem.summary is not None and mem.summary.refused == {"bad": 10}
    assert set(log.votes["behavior"].to_list()) == {"steady"}


def test_the_longest_lifetime_the_log_holds_is_accepted() -> None:
    assert check_ballot(Ballot("speed", 1.0, 1.0, 2**62), 100.0, {"speed"}) is None


def test_a_raising_on_output_is_a_fault_of_its_effector(tmp_path: Path) -> None:
    def boom(out: Any) -> None:
        raise RuntimeError("actuator unplugged")

    mem, log = _run(_agent(on_output=boom), tmp_path)
    faults = _faults(mem, "speed")
    assert len(faults) == 20 and faults[0] == "apply: RuntimeError: actuator unplugged"
    assert log.outputs.height == 20 and set(log.outputs["mode"].to_list()) == {"FUSED"}


class BadSetup(Counter):
    def setup(self) -> None:
        raise OSError("no device")


def test_a_setup_that_raises_at_start_is_a_fault_and_the_run_goes_on(tmp_path: Path) -> None:
    class BadBehavior(Fixed):
        def setup(self) -> None:
            raise SystemExit(0)

    class BadEffector(Effector):
        def setup(self) -> None:
            raise ValueError("calibration")

    agent = _agent(
        BadSetup("dead", hz(10)),
        BadBehavior("lazy", hz(10), [Ballot("speed", 9.0, 1.0, seconds(1))]),
        BadEffector("turn", hz(10)),
        Fixed("turner", hz(10), [Ballot("turn", 0.5, 1.0, seconds(1))]),
    )
    mem, log = _run(agent, tmp_path)
    assert _faults(mem, "dead") == ["setup: OSError: no device"]
    assert _faults(mem, "lazy") == ["setup: SystemExit: 0"]
    assert _faults(mem, "turn") == ["setup: ValueError: calibration"]
    assert "dead" not in log.readings  # a sensor whose setup failed never samples
    assert "lazy" not in set(log.votes["behavior"].to_list())  # the behavior is disabled
    turn = log.outputs.filter(log.outputs["effector"] == "turn")
    assert turn.height == 20 and set(turn["value"].to_list()) == {0.5}


@pytest.mark.parametrize(
    "raised", [SystemExit(0), KeyboardInterrupt(), Stop("user"), GeneratorExit()],
    ids=["SystemExit", "KeyboardInterrupt-raised", "BaseException", "GeneratorExit"],
)  # fmt: skip
def test_a_behavior_raising_a_base_exception_is_a_fault(
    tmp_path: Path, raised: BaseException
) -> None:
    def step(t: int, r: Any) -> Any:
        raise raised

    mem, log = _run(_agent(FromFunction("weird", hz(10), step)), tmp_path)
    assert _faults(mem, "weird")[0].startswith(type(raised).__name__)
    assert log.outputs.height == 20


def _policy(name: str, fn: Callable[..., Any]) -> str:
    register(Policy(name, fn, "a misbehaving test policy"))
    return name


@pytest.mark.parametrize(
    ("answer", "word"),
    [
        (10**400, "returned 1000"),
        (Fusion("x", Mode.FUSED), "returned 'x'"),  # type: ignore[arg-type]
        (Fusion(0.5, 7), "mode 7"),  # type: ignore[arg-type]
        (Fusion(0.5, Mode.OVERRIDE, 3), "winner 3"),  # type: ignore[arg-type]
        (float("nan"), "returned nan"),
        (SystemExit(0), "raised on effector 'speed' at t=0 ns: SystemExit: 0"),
        (KeyboardInterrupt(), "KeyboardInterrupt"),
        (Stop("x"), "Stop: x"),
    ],
    ids=["huge-int", "str-value", "mode-7", "int-winner", "nan", "SystemExit",
         "KeyboardInterrupt-raised", "BaseException"],
)  # fmt: skip
def test_a_misbehaving_policy_is_an_error_on_that_tick(
    tmp_path: Path, answer: Any, word: str
) -> None:
    def fuse(live: Any, ctx: Any) -> Any:
        if isinstance(answer, BaseException):
            raise answer
        return answer

    name = _policy(f"bad_{abs(hash(word)) % 10**8}", fuse)
    mem, log = _run(_agent(policy=name), tmp_path)
    faults = _faults(mem, "speed")
    assert len(faults) == 20 and word in faults[0], faults[0]
    assert set(log.outputs["mode"].to_list()) == {"IDLE"}  # never MODE_7
    assert log.outputs["value"].to_list() == [0.0] * 20


def test_a_mode_given_as_its_number_is_that_mode(tmp_path: Path) -> None:
    name = _policy("mode_by_number", lambda live, ctx: Fusion(0.25, 2, "steady"))  # type: ignore[arg-type]
    mem, log = _run(_agent(policy=name), tmp_path)
    assert not _faults(mem, "speed")
    assert set(log.outputs["mode"].to_list()) == {"OVERRIDE"}


def test_a_real_ctrl_c_still_stops_the_run(tmp_path: Path) -> None:
    def step(t: int, r: Any) -> Any:
        if t >= seconds(1):
            os.kill(os.getpid(), signal.SIGINT)
        return None

    mem = MemorySink()
    path = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt):
        _agent(FromFunction("ctrl_c", hz(10), step)).run(
            seconds(5), sinks=[mem, McapRecorder(path)]
        )
    assert mem.summary is not None and mem.summary.interrupted
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    log = load(path)
    assert not log.recovered and log.outputs.height == 10


@pytest.mark.parametrize(
    "kwargs",
    [{"duration_ns": 2**62 + 1}, {"duration_ns": 10**30}, {"physics_period_ns": 0}],
    ids=["2^62+1", "1e30", "physics-0"],
)
def test_run_lengths_beyond_the_log_are_refused(kwargs: dict[str, int]) -> None:
    from bbs_replay import ConfigError

    args = {"duration_ns": seconds(1), **kwargs}
    with pytest.raises(ConfigError, match="must be an int in"):
        _agent().run(args.pop("duration_ns"), **args)
