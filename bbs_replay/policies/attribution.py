"""Attribution: which of the counted votes produced an effector's output at a tick.

Each policy declares its :class:`Attribution`; the influence report's ``weight_share``, the
leader, the legs and the switch counts follow it. Per tick, :meth:`Attribution.shares` gives
each behavior its share of the output (the shares of a non-idle tick sum to 1, an idle tick
has none). A policy that declares none gets :data:`GENERIC`, and reports say so.

Where a policy runs vectorized, its attribution may too: :meth:`Attribution.on_slots` over
a supersede slot table, :meth:`Attribution.on_table` over a live table of any live rule
(compiled), :meth:`Attribution.on_intervals` over vote intervals when the live set has no
supersede. All give the per-tick shares' definition, vectorized.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..fusion import FuseContext, Fusion
from ..records import Mode
from ..vote import Vote
from .batch import LiveTable, SlotTable, override_key

WeightsFn = Callable[[Sequence[Vote], FuseContext, Fusion], Sequence[float]]


@dataclass
class Shares:
    """One effector under one policy, a column per tick and a row per behavior (name order).

    ``weight[j, i]`` is behavior ``j``'s share of the output at tick ``i`` (each non-idle
    column sums to 1, idle columns are 0); ``count`` the number of its votes the policy's live
    set held there (1 with supersede), ``live`` whether it had one; ``override`` whether it
    held the max-priority override; ``suppressed`` whether its live zero-priority vote was
    ignored because a positive-priority vote was live.
    """

    live: np.ndarray  # bool (nb, n)
    count: np.ndarray  # int64 (nb, n)
    weight: np.ndarray  # float64 (nb, n)
    override: np.ndarray  # bool (nb, n)
    suppressed: np.ndarray  # bool (nb, n)


@dataclass(frozen=True)
class Attribution:
    """How a policy attributes its output to the votes it counted.

    ``weights(live, ctx, fusion)`` returns a weight ``>= 0`` per live vote (same order);
    :meth:`shares` normalizes them. ``describe`` is the one-line definition reports print.
    ``equation1`` declares that the policy fuses by Equation 1 over its live set, so that
    its weights are the seed's (the named override winner, else ``p / sum p`` over the
    positive-priority votes, else equal) and the vectorized forms below, and the analyzers'
    vectorized coalitions, apply.
    """

    name: str
    describe: str
    weights: WeightsFn
    generic: bool = False
    equation1: bool = False

    def shares(self, live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> dict[str, float]:
        """Each behavior's share of the output at one tick: its votes' weights over the
        total (math.fsum), or ``1/n`` per vote when no weight is positive; none when idle."""
        if fusion.mode is Mode.IDLE or not live:
            return {}
        ws = self.weights(live, ctx, fusion)
        total = math.fsum(w for w in ws if w > 0.0)
        out: dict[str, float] = {}
        if total > 0.0:
            for v, w in zip(live, ws, strict=True):
                if w > 0.0:
                    out[v.behavior] = out.get(v.behavior, 0.0) + w / total
        else:
            for v in live:
                out[v.behavior] = out.get(v.behavior, 0.0) + 1.0 / len(live)
        return out

    def on_slots(self, table: SlotTable, mode: np.ndarray, winner: Sequence[str | None]) -> Shares:
        """The shares over a slot table (supersede, lifetimes), given the policy's modes and
        named winners per tick; only for ``equation1`` attributions."""
        if not self.equation1:
            raise ValueError(f"attribution {self.name!r} has no slot-table form")
        return _equation1_slots(table, mode, winner)

    def on_table(self, table: LiveTable) -> Shares:
        """The shares over a live table (any live rule and supersede: every live vote of
        the table counts), compiled; only for ``equation1`` attributions."""
        if not self.equation1:
            raise ValueError(f"attribution {self.name!r} has no live-table form")
        from . import kernels

        shape = (len(table.ticks), len(table.behaviors))  # filled tick by tick, then .T
        live, count = np.zeros(shape, dtype=bool), np.zeros(shape, dtype=np.int64)
        weight, over, supp = np.zeros(shape), np.zeros(shape, dtype=bool), np.zeros(shape, bool)
        kernels.equation1_shares(table.start, table.rows, table.behavior, table.priority,
                                 table.p_max, live, count, weight, over, supp)  # fmt: skip
        return Shares(live.T, count.T, weight.T, over.T, supp.T)

    def on_intervals(
        self,
        ticks: np.ndarray,
        rows: np.ndarray,
        arrival: np.ndarray,
        lifetime: np.ndarray,
        priority: np.ndarray,
        nb: int,
        *,
        consume_once: bool,
        p_max: float,
    ) -> Shares:
        """The shares when every live vote counts (no supersede): each vote is live over a run
        of ticks, so counts and priority sums come from difference arrays. ``rows`` is each
        vote's behavior row (votes in ``(arrival, seq)`` order); only for ``equation1``."""
        if not self.equation1:
            raise ValueError(f"attribution {self.name!r} has no interval form")
        return _equation1_intervals(ticks, rows, arrival, lifetime, priority, nb,
                                    consume_once=consume_once, p_max=p_max)  # fmt: skip


def winner_first(weights: WeightsFn) -> WeightsFn:
    """A named winner (an override, a pick) produced the output alone: its latest live vote
    weighs 1; otherwise ``weights`` decide."""

    def fn(live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> Sequence[float]:
        if fusion.winner is not None:
            mine = [k for k, v in enumerate(live) if v.behavior == fusion.winner]
            if mine:
                out = [0.0] * len(live)
                out[mine[-1]] = 1.0
                return out
        return weights(live, ctx, fusion)

    return fn


def _priority(live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> Sequence[float]:
    return [v.priority for v in live]


def _equal(live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> Sequence[float]:
    return [1.0] * len(live)


PRIORITY = Attribution(
    "priority",
    "the override winner, else each counted vote's priority over the sum (the seed's weights)",
    winner_first(_priority),
    equation1=True,
)
EQUAL = Attribution("equal", "every live vote an equal share", winner_first(_equal))
WINNER = Attribution(
    "winner", "the named winner alone (else priority weights)", winner_first(_priority)
)


def _picked_or_priority(live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> Sequence[float]:
    """The votes whose value is the output (a pick), else the priorities."""
    picked = [1.0 if v.value == fusion.value else 0.0 for v in live]
    return picked if any(picked) else [v.priority for v in live]


GENERIC = Attribution(
    "generic",
    "the policy declares no attribution: the named winner, else the votes whose value is "
    "the output, else priority weights",
    winner_first(_picked_or_priority),
    generic=True,
)


# --------------------------------------------------------------------------- vectorized


def _equation1_slots(table: SlotTable, mode: np.ndarray, winner: Sequence[str | None]) -> Shares:
    live, pri = table.live, table.priority
    nb, n = live.shape
    pos = live & (pri > 0.0)
    weight = np.zeros((nb, n))
    over = np.zeros((nb, n), dtype=bool)
    is_over = mode == int(Mode.OVERRIDE)
    if is_over.any():
        index = {b: j for j, b in enumerate(table.behaviors)}
        cols = np.flatnonzero(is_over)
        rows = np.array([index[winner[i]] for i in cols.tolist()], dtype=np.int64)  # type: ignore[index]
        over[rows, cols] = True
    den = (np.where(pos, pri, 0.0)).sum(axis=0)
    fused = mode == int(Mode.FUSED)
    fallback = mode == int(Mode.FALLBACK)
    n_live = live.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        weight = np.where(fused, np.where(pos, pri, 0.0) / den, weight)
        weight = np.where(fallback, live / np.maximum(n_live, 1), weight)
    weight = np.where(is_over, over.astype(np.float64), weight)
    suppressed = live & (pri == 0.0) & pos.any(axis=0)
    return Shares(live, live.astype(np.int64), weight, over, suppressed)


def _equation1_intervals(
    ticks: np.ndarray,
    j_of: np.ndarray,
    arr: np.ndarray,
    lifetime: np.ndarray,
    pri: np.ndarray,
    nb: int,
    *,
    consume_once: bool,
    p_max: float,
) -> Shares:
    n = len(ticks)
    s = np.searchsorted(ticks, arr, side="left")
    f = np.minimum(s + 1, n) if consume_once else np.searchsorted(ticks, arr + lifetime, "left")
    ok = f > s
    j_of, s, f, pri = j_of[ok], s[ok], f[ok], pri[ok]

    def run(weights: np.ndarray | None) -> np.ndarray:
        """Per behavior and tick, the sum of ``weights`` (1 if None) over live votes."""
        w = np.ones(len(s)) if weights is None else weights
        diff = np.bincount(j_of * (n + 1) + s, w, minlength=nb * (n + 1))
        diff -= np.bincount(j_of * (n + 1) + f, w, minlength=nb * (n + 1))
        out: np.ndarray = np.cumsum(diff.reshape(nb, n + 1), axis=1)[:, :n]
        return out

    count = np.rint(run(None)).astype(np.int64)
    is_pos = pri > 0.0
    count_pos = np.rint(run(is_pos.astype(np.float64))).astype(np.int64)
    count_zero = count - count_pos
    psum = np.where(count_pos > 0, run(np.where(is_pos, pri, 0.0)), 0.0)
    # the override (override_key): the latest-arriving live p_max vote; votes are in
    # (arrival, seq) order, so writing each one's live run in order leaves the latest one
    # where runs overlap
    top = override_key(np.ones(len(pri), dtype=bool), pri, np.arange(len(pri)), p_max) >= 0
    winner = np.full(n, -1, dtype=np.int64)
    for jj, ss, ff in zip(j_of[top].tolist(), s[top].tolist(), f[top].tolist(), strict=True):
        winner[ss:ff] = jj
    is_over = winner >= 0
    den = psum.sum(axis=0)
    total = count.sum(axis=0)
    has_pos = count_pos.sum(axis=0) > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        weight = np.where(has_pos, psum / den, np.where(total > 0, count / total, 0.0))
    over = np.zeros((nb, n), dtype=bool)
    cols = np.flatnonzero(is_over)
    over[winner[cols], cols] = True
    weight = np.where(is_over, over.astype(np.float64), weight)
    return Shares(count > 0, count, weight, over, (count_zero > 0) & has_pos)
