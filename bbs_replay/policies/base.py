"""A fusion policy is one object that owns what it is.

A :class:`Policy` carries its live rule and supersede setting, its per-tick function (the
live path, and the replayer's generic engine), its vectorized form where it has one (the
batch engine), and its :class:`Attribution`: which of the counted votes produced the output
at a tick. Nothing outside the policy decides anything by its name.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

from ..errors import PolicyError
from ..fusion import FuseContext, FuseFn, Fusion
from ..interrupts import describe, is_stop
from ..records import Mode
from ..vote import Vote

if TYPE_CHECKING:
    from .attribution import Attribution
    from .batch import BatchFn, WalkFn

LiveRule = Literal["lifetime", "consume_once"]
ParamKind = Literal["duration", "float"]


@dataclass(frozen=True)
class Param:
    """A policy parameter, given as ``NAME:KEY=VALUE,...`` (``decay:tau=0.2s``).

    ``duration`` values are integer nanoseconds, written with a unit (``ns``, ``us``,
    ``ms``, ``s``, ``min``; a bare number is seconds); ``float`` values are plain numbers in
    the effector's units. Values must satisfy ``lo < x <= hi``."""

    key: str
    kind: ParamKind
    default: float | int
    doc: str
    lo: float = 0.0
    hi: float = 1e12


@dataclass(frozen=True)
class Policy:
    """A registered fusion policy.

    ``live_rule`` says which votes are live: ``"lifetime"`` (design §2) or ``"consume_once"``
    (each vote counts at the first tick at or after its arrival only). ``supersede`` forces
    one slot per behavior on or off; ``None`` follows the run's setting.

    ``attribution`` says which votes produced the output at a tick (``None``: the generic
    one, and reports say so). ``batch`` is the policy's vectorized form over the live sets
    of a block of ticks (:class:`~bbs_replay.policies.batch.LiveTable`, built by the policy's
    own live rule and supersede), bit-identical to ``fuse``; ``None`` when it has none.
    ``walk`` is an optional second form of ``batch`` that fuses while the live sets are
    walked, without a table (:class:`~bbs_replay.policies.batch.WalkFn`); the batch engine
    tries it first on each block. It must give the bits of ``batch``.
    """

    name: str
    fuse: FuseFn
    summary: str
    live_rule: LiveRule = "lifetime"
    supersede: bool | None = None
    attribution: Attribution | None = None
    batch: BatchFn | None = None
    walk: WalkFn | None = None
    #: the parameters the policy takes, and a builder of the policy with given values
    params: tuple[Param, ...] = ()
    configure: Callable[[Mapping[str, float | int]], Policy] | None = None
    #: this instance's parameter values (all of ``params``; empty for a plain policy)
    settings: Mapping[str, float | int] = field(default_factory=dict)

    def uses_supersede(self, run_supersede: bool) -> bool:
        return run_supersede if self.supersede is None else self.supersede

    def batchable(self, run_supersede: bool) -> bool:
        """Whether the batch form applies under the run's supersede setting: whenever there
        is one (its live table is built by the policy's own live rule and supersede)."""
        return self.batch is not None

    @property
    def attributes(self) -> Attribution:
        """The attribution reports use: the declared one, else the generic one."""
        from .attribution import GENERIC

        return self.attribution if self.attribution is not None else GENERIC

    def run(self, live: Sequence[Vote], ctx: FuseContext) -> Fusion:
        """Call ``fuse`` and normalize its answer: a raise (any exception, ``SystemExit``
        included, but not a real Ctrl-C), a value that is not a finite double, a mode that is
        not one of :class:`Mode`, or a winner that is not a string becomes a
        :class:`PolicyError` naming the policy, the effector and the tick."""
        try:
            out = self.fuse(live, ctx)
        except BaseException as err:
            if is_stop(err):
                raise
            raise self.raised(err, ctx) from err
        return self.answer(out, bool(live), ctx)

    def raised(self, err: BaseException, ctx: FuseContext) -> PolicyError:
        """The error of a ``fuse`` that raised ``err`` at ``ctx``'s tick (``run``'s)."""
        return PolicyError(
            f"policy {self.name!r} raised on effector {ctx.effector!r} at t={ctx.t_ns} ns: "
            f"{describe(err)}"
        )

    def answer(self, out: object, any_live: bool, ctx: FuseContext) -> Fusion:
        """``fuse``'s answer ``out`` at ``ctx``'s tick, normalized as ``run`` does (a
        :class:`PolicyError` for one that is not valid); ``any_live``: whether a vote was
        live."""
        if out is None:
            return Fusion(None, Mode.IDLE) if not any_live else self._bad(ctx, "None")
        if not isinstance(out, Fusion):
            value = _finite(out)
            if value is None:
                return self._bad(ctx, _show(out))
            return Fusion(value, Mode.FUSED)
        mode = out.mode
        if not isinstance(mode, Mode):
            if isinstance(mode, bool) or not isinstance(mode, int) or mode not in _MODES:
                names = ", ".join(Mode.__members__)
                return self._bad(ctx, f"mode {_show(mode)}, not one of {names}")
            mode = Mode(mode)
        winner = out.winner
        if winner is not None and not isinstance(winner, str):
            return self._bad(ctx, f"winner {_show(winner)}, not a string")
        if out.value is None:
            if mode is not Mode.IDLE:
                return self._bad(ctx, f"no value with mode {mode.name}")
            return Fusion(None, mode, winner)
        value = _finite(out.value)
        if value is None:
            return self._bad(ctx, _show(out.value))
        if value is out.value and mode is out.mode:
            return out
        return Fusion(value, mode, winner)

    def _bad(self, ctx: FuseContext, what: str) -> Fusion:
        raise PolicyError(
            f"policy {self.name!r} returned {what} on effector {ctx.effector!r} at t={ctx.t_ns} ns"
        )


_MODES = frozenset(int(m) for m in Mode)


def _finite(x: object) -> float | None:
    """``x`` as a finite float (the log's double), else ``None``."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    try:
        f = float(x)
    except OverflowError:
        return None
    return f if math.isfinite(f) else None


def _show(x: object) -> str:
    try:
        text = repr(x)
    except Exception:
        return f"a {type(x).__name__}"
    return text if len(text) <= 60 else text[:57] + "..."


def run_policy(policy: Policy, live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """``policy.run(live, ctx)``: the normalized answer of one tick."""
    return policy.run(live, ctx)
