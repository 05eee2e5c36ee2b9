"""A synthetic agent with robot-like rates, for the log tests, benchmarks and golden fixture.

A test agent, not part of the package: tests import it as ``synthetic_agent`` (pytest puts
``tests/`` on the path), ``fixtures/logs/regenerate.py`` and the benchmarks add ``tests/``
to ``sys.path``. Every seeded component takes its seed at construction, so agents built
with different seeds never share streams.

No world: sensors make up seeded readings (every declared field type), behaviors vote with
seeded values and priorities that exercise every fusion mode (zero-priority fallback,
weighted, maximum-priority override, idle gaps), one behavior casts a refused vote now and
then, and one raises and is restarted, so every topic of the log format has messages.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from typing import Any, ClassVar

from bbs_replay import Agent, Ballot, Behavior, Effector, Idle, Reading, Sensor, hz, millis
from bbs_replay.components import FieldType

#: the module the agent description names for these classes (``"class"`` in ``bbs.run``): where
#: they lived when ``fixtures/logs/synthetic.mcap`` was recorded, so it regenerates byte for
#: byte. It is data only; nothing imports a class named by a log.
RECORDED_MODULE = "recorders.synthetic"


def seeded_rng(seed: int, name: str) -> random.Random:
    """The random stream of component ``name`` in the agent of ``seed``."""
    return random.Random(f"{seed}/{name}")


class Gps(Sensor):
    __module__ = RECORDED_MODULE
    fields: ClassVar[Mapping[str, FieldType]] = {"x": "double", "y": "double", "fix": "bool"}

    def __init__(self, name: str, period_ns: int, *, seed: int, **kw: Any) -> None:
        super().__init__(name, period_ns, **kw)
        self.seed = seed

    def setup(self) -> None:
        self.rng = seeded_rng(self.seed, self.name)

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        s = t_ns / 1e9
        return {"x": s * 0.8 + self.rng.gauss(0, 0.05), "y": math.sin(s / 7), "fix": True}


class Sonar(Sensor):
    __module__ = RECORDED_MODULE
    fields: ClassVar[Mapping[str, FieldType]] = {
        "ranges": "repeated double",
        "ids": "repeated int64",
        "labels": "repeated string",
    }

    def __init__(self, name: str, period_ns: int, *, seed: int, **kw: Any) -> None:
        super().__init__(name, period_ns, **kw)
        self.seed = seed

    def setup(self) -> None:
        self.rng = seeded_rng(self.seed, self.name)

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        ranges = [round(self.rng.uniform(0.2, 8.0), 3) for _ in range(4)]
        return {"ranges": ranges, "ids": [1, 2, 3, 4], "labels": ["fl", "fr", "rl", "rr"]}


class Status(Sensor):
    __module__ = RECORDED_MODULE
    fields: ClassVar[Mapping[str, FieldType]] = {"state": "string", "tick": "int64"}

    def setup(self) -> None:
        self.n = 0

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        self.n += 1
        return {"state": "ok" if self.n % 10 else "check", "tick": self.n}


class Noisy(Behavior):
    """Votes on both effectors with seeded values; priorities cover 0, (0, p_max) and p_max."""

    __module__ = RECORDED_MODULE

    def __init__(
        self, name: str, period_ns: int, priorities: list[float], *, seed: int, **kw: Any
    ) -> None:
        super().__init__(name, period_ns, **kw)
        self.priorities = priorities
        self.seed = seed

    def setup(self) -> None:
        self.rng = seeded_rng(self.seed, self.name)

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot]:
        r = self.rng
        phase = t_ns % 10_000_000_000
        if r.random() < 0.1 or phase >= 9_500_000_000:
            return []  # now and then, and at the end of every 10 s: silence (IDLE)
        if phase >= 9_000_000_000 and any(self.priorities):
            return []  # before that, only zero-priority votes (FALLBACK)
        out = [
            Ballot("speed", r.uniform(-0.5, 2.5), r.choice(self.priorities), millis(300)),
            Ballot("heading", r.uniform(-3.5, 3.5), r.choice(self.priorities), millis(200)),
        ]
        if r.random() < 0.002:
            out.append(Ballot("speed", float("nan"), 1.0, millis(100)))  # refused
        return out


class Flaky(Behavior):
    """Raises now and then (restarted by the runtime)."""

    __module__ = RECORDED_MODULE

    def setup(self) -> None:
        self.n = 0

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot]:
        self.n += 1
        if self.n % 37 == 0:
            raise RuntimeError(f"flaky step {self.n}")
        return [Ballot("heading", 0.0, 2.0, millis(150))]


def agent(seed: int = 0, *, policy: str = "weighted", fast: int = 1) -> Agent:
    """The synthetic agent of ``seed``; ``fast`` multiplies every rate (for big benchmark
    logs)."""
    a = Agent(p_max=100.0, policy=policy)
    a.add(
        Gps("gps", hz(20 * fast), seed=seed),
        Sonar("sonar", hz(10 * fast), phase_ns=millis(3), seed=seed),
        Status("status", hz(2)),
        Noisy("cruise", hz(5 * fast), [1.0, 2.0], seed=seed),
        Noisy("wander", hz(10 * fast), [0.0], jitter_ns=millis(20) // fast, seed=seed),
        Noisy("avoid", hz(20 * fast), [0.0, 5.0, 50.0, 100.0], sensors=["sonar"],
              latency_ns=millis(7), seed=seed),
        Noisy("track", hz(50 * fast), [0.0, 3.0, 10.0], sensors=["gps"], latency_ns=millis(2),
              seed=seed),
        Flaky("flaky", hz(4), on_fault="restart", max_restarts=1000),
        Effector("speed", hz(20 * fast), lo=0.0, hi=2.0, idle=Idle.fixed(0.0)),
        Effector("heading", hz(20 * fast), lo=-3.0, hi=3.0),
    )  # fmt: skip
    return a
