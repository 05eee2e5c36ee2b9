"""Sinks: where a run's events go. The runtime calls them; it imports no recorder.

A sink implements :class:`Sink` (or subclasses :class:`BaseSink` and overrides what it needs).
Calls come in event-time order: ``start``, then ``reading``/``vote``/``output``/``event``/
``world`` as they happen (a vote when it *arrives*), then ``finish`` exactly once, also when
the run stops on an error or Ctrl-C.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from .records import EffectorOutput, Event, Reading
from .vote import Vote


@dataclass(frozen=True)
class RunInfo:
    """The run's configuration: with it a log can be replayed and re-simulated.

    ``clock`` is ``"sim"`` (times from run start) or ``"wall"`` (Unix epoch ns).
    """

    package_version: str
    policy: str
    p_max: float
    supersede: bool
    seed: int
    duration_ns: int
    agent: Mapping[str, Any]
    scenario: str = ""
    clock: str = "sim"
    start_ns: int = 0


@dataclass
class RunSummary:
    """What happened, counted. ``interrupted`` is set when the run ended on an error, Ctrl-C
    or a stop signal rather than at its end time; ``mission`` holds a world's metrics if it
    has any. In real time, ``deadline_misses`` counts missed activations and late ticks per
    component, and a sink that drops records under load counts them in ``dropped`` (per
    kind: ``votes``, ``outputs``, ``readings``, ``events``, ``world``)."""

    end_ns: int = 0
    readings: int = 0
    votes: int = 0
    outputs: int = 0
    events: int = 0
    refused: dict[str, int] = field(default_factory=dict)
    faults: dict[str, int] = field(default_factory=dict)
    interrupted: bool = False
    mission: dict[str, Any] = field(default_factory=dict)
    deadline_misses: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)


@runtime_checkable
class Sink(Protocol):
    def start(self, run: RunInfo) -> None: ...
    def reading(self, reading: Reading) -> None: ...
    def vote(self, vote: Vote) -> None: ...
    def output(self, output: EffectorOutput) -> None: ...
    def event(self, event: Event) -> None: ...
    def world(self, t_ns: int, snapshot: Mapping[str, Any]) -> None: ...
    def finish(self, summary: RunSummary) -> None: ...


class BaseSink:
    """A sink that ignores everything; subclass and override what you need."""

    def start(self, run: RunInfo) -> None:
        pass

    def reading(self, reading: Reading) -> None:
        pass

    def vote(self, vote: Vote) -> None:
        pass

    def output(self, output: EffectorOutput) -> None:
        pass

    def event(self, event: Event) -> None:
        pass

    def world(self, t_ns: int, snapshot: Mapping[str, Any]) -> None:
        pass

    def finish(self, summary: RunSummary) -> None:
        pass


class MemorySink(BaseSink):
    """Keeps every event in lists, in arrival order: for tests and the Python API."""

    def __init__(self) -> None:
        self.run: RunInfo | None = None
        self.readings: list[Reading] = []
        self.votes: list[Vote] = []
        self.outputs: list[EffectorOutput] = []
        self.events: list[Event] = []
        self.worlds: list[tuple[int, Mapping[str, Any]]] = []
        self.summary: RunSummary | None = None

    def start(self, run: RunInfo) -> None:
        self.run = run

    def reading(self, reading: Reading) -> None:
        self.readings.append(reading)

    def vote(self, vote: Vote) -> None:
        self.votes.append(vote)

    def output(self, output: EffectorOutput) -> None:
        self.outputs.append(output)

    def event(self, event: Event) -> None:
        self.events.append(event)

    def world(self, t_ns: int, snapshot: Mapping[str, Any]) -> None:
        self.worlds.append((t_ns, snapshot))

    def finish(self, summary: RunSummary) -> None:
        self.summary = summary

    def outputs_of(self, effector: str) -> list[EffectorOutput]:
        return [o for o in self.outputs if o.effector == effector]

    def votes_of(self, effector: str, behavior: str | None = None) -> list[Vote]:
        return [
            v
            for v in self.votes
            if v.effector == effector and (behavior is None or v.behavior == behavior)
        ]
