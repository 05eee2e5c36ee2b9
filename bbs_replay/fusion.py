"""Fusion's building blocks: a policy's answer, its context, the live-vote set, the override
rule, the idle rule and the clamp. The policies themselves live in :mod:`bbs_replay.policies`.

A policy is a pure function ``fuse(live, ctx) -> Fusion`` over the live votes of one
effector at one tick, with no I/O; the only state it may keep is ``ctx.state``, a dict the
caller owns (one per effector and run) and passes in. The live effector and the replayer call
the same registered functions, so fusing the same live set gives the same bits.

**Summation order.** ``LiveSet.live`` returns votes sorted by ``(behavior, arrival_ns, seq)``,
and every built-in policy sums in that order. With supersede on (one slot per behavior) that
is simply the behaviors in name order, which lets the replayer gather a (ticks x behaviors)
table and add it column by column, bit-identical to this scalar loop.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, Protocol

from .errors import ConfigError
from .records import Mode, Reading
from .vote import RecordTuple, Vote

#: the names of components and policies (design §3)
NAME_RE = re.compile(r"[a-z][a-z0-9_]*\Z")


class _FusionFields(NamedTuple):
    value: float | None
    mode: Mode
    winner: str | None = None


class Fusion(RecordTuple, _FusionFields):
    """A policy's answer for one tick: ``Fusion(value, mode, winner=None)``. ``value`` is
    ``None`` only with mode ``IDLE``. Immutable; equal only to a ``Fusion`` of the same
    fields, hashable, not ordered. A named tuple underneath (as :class:`Vote`): a policy
    builds one a tick, a replay hundreds of thousands, and a tuple is cheaper to build than
    a frozen dataclass."""

    __slots__ = ()


@dataclass(slots=True)
class FuseContext:
    """What a policy may know besides the live votes: the tick time, ``p_max``, the
    effector's name and range, and ``state``, a dict owned by the caller (one per effector and
    run, empty at the start) for policies that remember, such as ``wta_incumbent``.

    Four more fields serve policies that arbitrate like a multiplexer (``twist_mux``); every
    other policy ignores them, and they are empty unless the log or agent declares them:

    - ``trigger``: for an event-driven effector (one that ticks on arrivals, no period), the
      vote whose arrival caused this tick (the latest to arrive at ``t_ns``); ``None`` at a
      periodic tick, or at a replayed tick with no arrival at exactly its time.
    - ``readings``: the latest reading, at or before ``t_ns``, of each sensor the effector
      reads (its ``sensors``), ``None`` before the first one: e.g. lock topics.
    - ``config``: the policy's configuration as the log's agent carries it
      (``policy_config[<policy name>]``: e.g. twist_mux's inputs and locks; not the
      command-line parameters of ``NAME:KEY=VALUE``, which the policy object holds).
    - ``ranks``: the behaviors' declared tie-break ranks (lower first), for policies that
      break priority ties by configuration order.
    """

    t_ns: int
    p_max: float
    effector: str
    lo: float = -math.inf
    hi: float = math.inf
    state: dict[str, Any] = field(default_factory=dict)
    trigger: Vote | None = None
    readings: Mapping[str, Reading | None] = field(default_factory=dict)
    config: Mapping[str, Any] = field(default_factory=dict)
    ranks: Mapping[str, int] = field(default_factory=dict)


class FuseFn(Protocol):
    def __call__(self, live: Sequence[Vote], ctx: FuseContext, /) -> Fusion | float | None: ...


# --------------------------------------------------------------------------- live set


class LiveSet:
    """The votes an effector holds, and which of them are live at a tick.

    Votes must be added in arrival order (``(arrival_ns, seq)``), and only once they have
    arrived. With ``supersede`` a behavior has one slot: its newest vote replaces the older
    one, even if the newer one expires first. With ``consume_once`` lifetimes are ignored and a
    vote is live at the first :meth:`live` call at or after its arrival only.
    """

    __slots__ = ("_pending", "_slots", "consume_once", "supersede")

    def __init__(self, *, supersede: bool = True, consume_once: bool = False) -> None:
        self.supersede = supersede
        self.consume_once = consume_once
        self._slots: dict[str, Vote] = {}
        self._pending: list[Vote] = []

    def add(self, vote: Vote) -> None:
        if self.supersede:
            self._slots[vote.behavior] = vote
        else:
            self._pending.append(vote)

    def extend(self, votes: Iterable[Vote]) -> None:
        for v in votes:
            self.add(v)

    def live(self, t_ns: int) -> list[Vote]:
        """The live votes at ``t_ns`` in summation order; drops what can no longer be live."""
        if self.consume_once:
            held = list(self._slots.values()) if self.supersede else self._pending
            out = [v for v in held if v.arrival_ns <= t_ns]
            if self.supersede:
                for v in out:
                    del self._slots[v.behavior]
            else:
                self._pending = [v for v in held if v.arrival_ns > t_ns]
        elif self.supersede:
            out = []
            for name in sorted(self._slots):
                v = self._slots[name]
                if t_ns >= v.arrival_ns + v.lifetime_ns:
                    del self._slots[name]
                elif v.arrival_ns <= t_ns:
                    out.append(v)
            return out
        else:
            self._pending = [v for v in self._pending if t_ns < v.arrival_ns + v.lifetime_ns]
            out = [v for v in self._pending if v.arrival_ns <= t_ns]
        out.sort(key=_order_key)
        return out


def _order_key(v: Vote) -> tuple[str, int, int]:
    return (v.behavior, v.arrival_ns, v.seq)


# --------------------------------------------------------------------------- effector rule


@dataclass(frozen=True, slots=True)
class Idle:
    """What an effector outputs when no vote is live: hold the last output (``initial``
    before the first one), or a fixed value."""

    rule: Literal["hold", "fixed"] = "hold"
    value: float = 0.0

    @classmethod
    def hold(cls, initial: float = 0.0) -> Idle:
        return cls("hold", initial)

    @classmethod
    def fixed(cls, value: float) -> Idle:
        return cls("fixed", value)

    def to_json(self) -> dict[str, Any]:
        return {"rule": self.rule, "value": self.value}

    @classmethod
    def from_json(cls, obj: Any) -> Idle:
        if isinstance(obj, dict) and obj.get("rule") in ("hold", "fixed"):
            return cls(obj["rule"], float(obj.get("value", 0.0)))
        raise ConfigError(f"idle rule must be {{'rule': 'hold'|'fixed', 'value': x}}, got {obj!r}")


def finish(
    fusion: Fusion, lo: float, hi: float, idle: Idle, last: float | None
) -> tuple[float, Mode, str | None, bool]:
    """Apply the idle rule and the clamp to a policy's answer.

    Returns ``(value, mode, winner, clamped)``. ``last`` is the effector's previous output
    (``None`` before its first tick).
    """
    if fusion.value is None:
        value = idle.value if idle.rule == "fixed" or last is None else last
        mode, winner = Mode.IDLE, None
    else:
        value, mode, winner = fusion.value, fusion.mode, fusion.winner
    clamped_value = bound(value, lo, hi)
    return clamped_value, mode, winner, clamped_value != value


# --------------------------------------------------------------------------- the override rule


def top_vote(live: Sequence[Vote], p_max: float) -> Vote | None:
    """The override rule of design §2, the one scalar definition: among the live votes with
    ``priority == p_max``, the latest-arriving one (largest ``(arrival_ns, seq)``); ``None``
    when there is none. Its vectorized twin is ``policies.batch.override_key``."""
    top: Vote | None = None
    for v in live:
        if v.priority == p_max and (
            top is None or (v.arrival_ns, v.seq) > (top.arrival_ns, top.seq)
        ):
            top = v
    return top


def plain_mean(votes: Sequence[Vote]) -> float:
    """Mean of the values, summed in the given order, bounded to their range."""
    s = 0.0
    lo = math.inf
    hi = -math.inf
    for v in votes:
        x = v.value
        s += x
        if x < lo:
            lo = x
        if x > hi:
            hi = x
    return bound(s / len(votes), lo, hi)


def bound(x: float, lo: float, hi: float) -> float:
    """``x`` limited to ``[lo, hi]`` by strict comparisons only, so that a value equal to a
    bound (``0.0`` against ``-0.0`` included) is kept as it is: the vectorized replay does
    the same with ``np.where`` and gets the same bits."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x
