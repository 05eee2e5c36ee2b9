"""Votes: what a behavior casts (``Ballot``) and what an effector fuses (``Vote``).

A behavior returns ballots from ``step``. The runtime validates each one at cast time
(design §2: finite value, priority in ``[0, p_max]``, integer lifetime > 0, a known effector),
refuses and counts the bad ones, and turns the good ones into immutable ``Vote`` records when
they arrive at the effector, stamped with the arrival time and a global sequence number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from .timeutil import MAX_NS


@dataclass(frozen=True, slots=True)
class Ballot:
    """A proposal from a behavior: set ``effector`` to ``value`` with ``priority`` for
    ``lifetime_ns`` nanoseconds."""

    effector: str
    value: float
    priority: float
    lifetime_ns: int


class RecordTuple(tuple):  # type: ignore[type-arg]
    """The comparisons of a record kept in a named tuple (:class:`Vote`, ``Fusion``): equal
    only to a record of its own class with equal fields, hashable, not ordered, never equal
    to a plain tuple. Put first among the bases, before the named tuple of the fields."""

    __slots__ = ()

    def __eq__(self, other: object) -> bool:
        if other.__class__ is self.__class__:
            return tuple.__eq__(self, other)
        return False if isinstance(other, tuple) else NotImplemented

    def __ne__(self, other: object) -> bool:
        if other.__class__ is self.__class__:
            return tuple.__ne__(self, other)
        return True if isinstance(other, tuple) else NotImplemented

    __hash__ = tuple.__hash__

    def __lt__(self, other: object) -> bool:
        return NotImplemented

    __le__ = __gt__ = __ge__ = __lt__


class _VoteFields(NamedTuple):
    behavior: str
    effector: str
    value: float
    priority: float
    lifetime_ns: int
    cast_ns: int
    arrival_ns: int
    seq: int


class Vote(RecordTuple, _VoteFields):
    """A vote as the effector sees it, and as the log records it.

    Live at tick ``t`` iff ``arrival_ns <= t < arrival_ns + lifetime_ns``. ``seq`` is the
    agent-wide arrival sequence number: strictly increasing, it orders votes arriving at the
    same time.

    Immutable, built as ``Vote(behavior, effector, value, priority, lifetime_ns, cast_ns,
    arrival_ns, seq)`` (or by keywords); equal to another ``Vote`` of the same fields only,
    hashable, not ordered. Why a tuple underneath (a named tuple, not a slotted dataclass):
    the replayer's per-tick engines build up to a million of them, and a tuple is built in
    one C call from its fields (:meth:`VoteArrays.to_votes`), about half the cost of
    filling eight slots."""

    __slots__ = ()

    @property
    def expires_ns(self) -> int:
        """First time at which the vote is no longer live."""
        return self.arrival_ns + self.lifetime_ns

    def is_live(self, t_ns: int) -> bool:
        """Half-open lifetime: live at ``arrival_ns``, dead at ``arrival_ns + lifetime_ns``."""
        return self.arrival_ns <= t_ns < self.arrival_ns + self.lifetime_ns


def check_ballot(
    ballot: object, p_max: float, effectors: frozenset[str] | set[str]
) -> tuple[str, str] | None:
    """Return ``(field, problem)`` if ``ballot`` breaks the vote rules, else ``None``.

    The rules are what the log can hold (docs/log-format.md): a finite double value, a
    priority in ``[0, p_max]``, an integer lifetime in ``[1, MAX_NS]`` (so that arrival plus
    lifetime fits the log's int64), an effector the agent has. Never raises, whatever
    ``ballot`` holds. Kept as a pure function so the runtime, the replayer and user code share
    one rule.
    """
    if not isinstance(ballot, Ballot):
        return ("ballot", f"must be a Ballot, got {type(ballot).__name__}")
    eff = ballot.effector
    if not isinstance(eff, str):
        return ("effector", f"must be a string, got {type(eff).__name__}")
    if eff not in effectors:
        return ("effector", f"is unknown: {eff[:80]!r}")
    value = _as_double(ballot.value)
    if isinstance(value, str):
        return ("value", value)
    prio = _as_double(ballot.priority, finite=False)
    if isinstance(prio, str):
        return ("priority", prio)
    if not (0.0 <= prio <= p_max):  # also false for NaN
        return ("priority", f"must be in [0, {p_max:g}], got {prio}")
    life = ballot.lifetime_ns
    if isinstance(life, bool) or not isinstance(life, int):
        return ("lifetime_ns", f"must be an int number of ns, got {type(life).__name__}")
    if life <= 0:
        return ("lifetime_ns", f"must be > 0, got {life}")
    if life > MAX_NS:
        return ("lifetime_ns", f"must be at most {MAX_NS} ns (146 years), got {life:.3g}")
    return None


def _as_double(x: object, *, finite: bool = True) -> float | str:
    """``x`` as a (finite) float, or the problem with it."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        return f"must be a number, got {type(x).__name__}"
    try:
        f = float(x)
    except OverflowError:
        bits = x.bit_length() if isinstance(x, int) else 0
        return f"must be a finite double, got an int of {bits} bits"
    if finite and not math.isfinite(f):
        return f"must be finite, got {f}"
    return f
