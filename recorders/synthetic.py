"""A synthetic agent with robot-like rates, for the log tests, benchmarks and golden fixture.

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


class _Seeded:
    seed_base = 0

    def _rng(self, name: str) -> random.Random:
        return random.Random(f"{_Seeded.seed_base}/{name}")


class Gps(Sensor, _Seeded):
    fields: ClassVar[Mapping[str, FieldType]] = {"x": "double", "y": "double", "fix": "bool"}

    def setup(self) -> None:
        self.rng = self._rng(self.name)

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        s = t_ns / 1e9
        return {"x": s * 0.8 + self.rng.gauss(0, 0.05), "y": math.sin(s / 7), "fix": True}


class Sonar(Sensor, _Seeded):
    fields: ClassVar[Mapping[str, FieldType]] = {
        "ranges": "repeated double",
        "ids": "repeated int64",
        "labels": "repeated string",
    }

    def setup(self) -> None:
        self.rng = self._rng(self.name)

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        ranges = [round(self.rng.uniform(0.2, 8.0), 3) for _ in range(4)]
        return {"ranges": ranges, "ids": [1, 2, 3, 4], "labels": ["fl", "fr", "rl", "rr"]}


class Status(Sensor):
    fields: ClassVar[Mapping[str, FieldType]] = {"state": "string", "tick": "int64"}

    def setup(self) -> None:
        self.n = 0

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        self.n += 1
        return {"state": "ok" if self.n % 10 else "check", "tick": self.n}


class Noisy(Behavior, _Seeded):
    """Votes on both effectors with seeded values; priorities cover 0, (0, p_max) and p_max."""

    def __init__(self, name: str, period_ns: int, priorities: list[float], **kw: Any) -> None:
        super().__init__(name, period_ns, **kw)
        self.priorities = priorities

    def setup(self) -> None:
        self.rng = self._rng(self.name)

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

    def setup(self) -> None:
        self.n = 0

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot]:
        self.n += 1
        if self.n % 37 == 0:
            raise RuntimeError(f"flaky step {self.n}")
        return [Ballot("heading", 0.0, 2.0, millis(150))]


def agent(seed: int = 0, *, policy: str = "weighted", fast: int = 1) -> Agent:
    """The synthetic agent; ``fast`` multiplies every rate (for big benchmark logs)."""
    _Seeded.seed_base = seed
    a = Agent(p_max=100.0, policy=policy)
    a.add(
        Gps("gps", hz(20 * fast)),
        Sonar("sonar", hz(10 * fast), phase_ns=millis(3)),
        Status("status", hz(2)),
        Noisy("cruise", hz(5 * fast), [1.0, 2.0]),
        Noisy("wander", hz(10 * fast), [0.0], jitter_ns=millis(20) // fast),
        Noisy("avoid", hz(20 * fast), [0.0, 5.0, 50.0, 100.0], sensors=["sonar"],
              latency_ns=millis(7)),
        Noisy("track", hz(50 * fast), [0.0, 3.0, 10.0], sensors=["gps"], latency_ns=millis(2)),
        Flaky("flaky", hz(4), on_fault="restart", max_restarts=1000),
        Effector("speed", hz(20 * fast), lo=0.0, hi=2.0, idle=Idle.fixed(0.0)),
        Effector("heading", hz(20 * fast), lo=-3.0, hi=3.0),
    )  # fmt: skip
    return a
