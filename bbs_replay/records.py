"""The runtime's event records: what sinks receive besides votes.

All are frozen, slotted values with integer-nanosecond times, so a run's event stream can be
compared for equality (determinism tests) and written to a log field by field.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any


class Mode(IntEnum):
    """How an effector's output was produced at a tick (design §2). The numbers are the
    protobuf enum values of ``bbs.v1.EffectorOutput.Mode``."""

    FUSED = 1
    OVERRIDE = 2
    FALLBACK = 3
    IDLE = 4


@dataclass(frozen=True, slots=True)
class EffectorOutput:
    """One effector tick: the fused (or idle) value after clamping."""

    effector: str
    t_ns: int
    value: float
    mode: Mode
    n_live: int
    winner: str | None
    clamped: bool


@dataclass(frozen=True, slots=True)
class Reading:
    """A sensor sample: ``data`` holds the sensor's declared fields."""

    sensor: str
    t_ns: int
    data: Mapping[str, Any] = field(hash=False)


class EventKind:
    """The ``kind`` strings of ``bbs.v1.Event`` (an open set: others may appear in logs)."""

    STARTED = "started"
    FINISHED = "finished"
    ENABLED = "enabled"
    DISABLED = "disabled"
    FAULT = "fault"
    RESTARTED = "restarted"
    REFUSED_VOTE = "refused_vote"
    #: real time: a component missed its schedule (a behavior or sensor still busy at its
    #: next activation, an effector tick fired later than its tolerance)
    DEADLINE_MISS = "deadline_miss"
    #: a sink could not keep up and dropped records (counted per kind in the detail)
    DROPPED = "dropped"


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened to a component: switched on/off, a fault, a refused vote."""

    t_ns: int
    kind: str
    component: str
    detail: str = ""
