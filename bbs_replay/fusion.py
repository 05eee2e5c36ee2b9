"""Fusion: the live-vote set, the policy registry, and the seed's rule (``weighted``).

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

import importlib
import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Literal, Protocol, TypeVar

from .errors import ConfigError, PolicyError
from .records import Mode
from .vote import Vote

NAME_RE = re.compile(r"[a-z][a-z0-9_]*\Z")
ENTRY_POINT_GROUP = "bbs_replay.policies"

LiveRule = Literal["lifetime", "consume_once"]
F = TypeVar("F", bound=Callable[..., Any])


@dataclass(frozen=True, slots=True)
class Fusion:
    """A policy's answer for one tick. ``value`` is ``None`` only with mode ``IDLE``."""

    value: float | None
    mode: Mode
    winner: str | None = None


@dataclass(slots=True)
class FuseContext:
    """What a policy may know besides the live votes: the tick time, ``p_max``, the
    effector's name and range, and ``state``, a dict owned by the caller (one per effector and
    run, empty at the start) for policies that remember, such as ``wta_incumbent``."""

    t_ns: int
    p_max: float
    effector: str
    lo: float = -math.inf
    hi: float = math.inf
    state: dict[str, Any] = field(default_factory=dict)


class FuseFn(Protocol):
    def __call__(self, live: Sequence[Vote], ctx: FuseContext, /) -> Fusion | float | None: ...


@dataclass(frozen=True)
class Policy:
    """A registered fusion policy.

    ``live_rule`` says which votes are live: ``"lifetime"`` (design §2) or ``"consume_once"``
    (each vote counts at the first tick at or after its arrival only). ``supersede`` forces
    one slot per behavior on or off; ``None`` follows the run's setting.
    """

    name: str
    fuse: FuseFn
    summary: str
    live_rule: LiveRule = "lifetime"
    supersede: bool | None = None

    def uses_supersede(self, run_supersede: bool) -> bool:
        return run_supersede if self.supersede is None else self.supersede


_REGISTRY: dict[str, Policy] = {}


def register(policy: Policy) -> Policy:
    """Add ``policy`` to the registry (names follow ``[a-z][a-z0-9_]*``)."""
    if not NAME_RE.match(policy.name):
        raise ConfigError(f"policy name {policy.name!r} must match [a-z][a-z0-9_]*")
    _REGISTRY[policy.name] = policy
    return policy


def policy(
    name: str,
    summary: str,
    *,
    live_rule: LiveRule = "lifetime",
    supersede: bool | None = None,
) -> Callable[[F], F]:
    """Decorator form of :func:`register`."""

    def deco(fn: F) -> F:
        register(Policy(name, fn, summary, live_rule=live_rule, supersede=supersede))
        return fn

    return deco


def available() -> list[Policy]:
    """Built-in and entry-point policies, by name."""
    _load_builtins()
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            try:
                _REGISTRY[ep.name] = _as_policy(ep.name, ep.load())
            except Exception:  # a broken plugin must not hide the others
                continue
    return [_REGISTRY[k] for k in sorted(_REGISTRY)]


def get_policy(spec: str) -> Policy:
    """Resolve a policy by registry name, entry point name, or ``module:function``."""
    _load_builtins()
    if spec in _REGISTRY:
        return _REGISTRY[spec]
    if ":" in spec:
        mod_name, _, attr = spec.partition(":")
        try:
            module = importlib.import_module(mod_name)
        except Exception as err:
            raise PolicyError(f"policy {spec!r}: cannot import module {mod_name!r}: {err}") from err
        try:
            obj = getattr(module, attr)
        except AttributeError as err:
            raise PolicyError(f"policy {spec!r}: module {mod_name!r} has no {attr!r}") from err
        return _as_policy(spec, obj)
    for ep in entry_points(group=ENTRY_POINT_GROUP, name=spec):
        try:
            return _as_policy(spec, ep.load())
        except Exception as err:
            raise PolicyError(f"policy {spec!r}: entry point does not load: {err}") from err
    known = ", ".join(sorted(_REGISTRY))
    raise PolicyError(f"unknown policy {spec!r} (known: {known}; or use module:function)")


def _as_policy(name: str, obj: object) -> Policy:
    if isinstance(obj, Policy):
        return obj
    if callable(obj):
        doc = (getattr(obj, "__doc__", None) or "user policy").strip().splitlines()[0]
        return Policy(name, obj, doc)
    raise PolicyError(f"policy {name!r} is neither a Policy nor a function")


def _load_builtins() -> None:
    # The extra policies live in their own module; importing it registers them.
    if "weighted_accumulate" not in _REGISTRY:
        importlib.import_module("bbs_replay.policies")


def run_policy(policy: Policy, live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Call ``policy`` and normalize its answer; a raise or a non-finite value becomes a
    :class:`PolicyError` naming the policy, the effector and the tick."""
    try:
        out = policy.fuse(live, ctx)
    except Exception as err:
        raise PolicyError(
            f"policy {policy.name!r} raised on effector {ctx.effector!r} at t={ctx.t_ns} ns: "
            f"{type(err).__name__}: {err}"
        ) from err
    if out is None:
        return Fusion(None, Mode.IDLE) if not live else _bad(policy, ctx, "None")
    if not isinstance(out, Fusion):
        if isinstance(out, bool) or not isinstance(out, int | float):
            return _bad(policy, ctx, repr(out))
        out = Fusion(float(out), Mode.FUSED)
    if out.value is None:
        if out.mode is not Mode.IDLE:
            return _bad(policy, ctx, f"no value with mode {out.mode.name}")
        return out
    if not math.isfinite(out.value):
        return _bad(policy, ctx, repr(out.value))
    return out


def _bad(policy: Policy, ctx: FuseContext, what: str) -> Fusion:
    raise PolicyError(
        f"policy {policy.name!r} returned {what} on effector {ctx.effector!r} at t={ctx.t_ns} ns"
    )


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


# --------------------------------------------------------------------------- the seed's rule


@policy("weighted", "the seed's rule: priority-weighted mean, 0-priority only alone, p_max wins")
def weighted(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Equation 1 of the seed with its two special cases (design §2).

    1. Some live vote has ``priority == p_max``: the latest-arriving one (largest
       ``(arrival, seq)``) alone decides; mode ``OVERRIDE``.
    2. Else the votes with ``priority > 0``: ``sum(p*x) / sum(p)`` in summation order, then
       bounded to the range of those votes' values (so rounding can never leave it); ``FUSED``.
    3. Else (all live votes have priority 0): their plain mean; ``FALLBACK``.
    4. Else ``IDLE``.
    """
    p_max = ctx.p_max
    top: Vote | None = None
    for v in live:
        if v.priority == p_max and (
            top is None or (v.arrival_ns, v.seq) > (top.arrival_ns, top.seq)
        ):
            top = v
    if top is not None:
        return Fusion(top.value, Mode.OVERRIDE, top.behavior)
    num = 0.0
    den = 0.0
    lo = math.inf
    hi = -math.inf
    for v in live:
        p = v.priority
        if p > 0.0:
            x = v.value
            num += p * x
            den += p
            if x < lo:
                lo = x
            if x > hi:
                hi = x
    if den > 0.0:
        return Fusion(bound(num / den, lo, hi), Mode.FUSED)
    if live:
        return Fusion(plain_mean(live), Mode.FALLBACK)
    return Fusion(None, Mode.IDLE)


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
