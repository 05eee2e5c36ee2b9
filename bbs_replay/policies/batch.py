"""Policies' vectorized forms: fusion of many ticks at once.

A batch form fuses a block of ticks of one effector from a :class:`LiveTable`: each tick's
live votes (by the policy's own live rule and supersede setting) as rows of the effector's
vote columns, in summation order (behavior, arrival, seq), the order ``LiveSet.live`` gives.
:class:`LiveWalker` builds the tables block after block (the live-set bookkeeping of
``fusion.LiveSet``, compiled), so memory stays bounded whatever the run's length. A batch form
must give the bits of the policy's per-tick ``fuse``; where it cannot for some tick it sets
``out.defer[i]`` and the engine calls the per-tick policy there.

The built-ins' batch forms call the compiled kernels of ``kernels.py`` (numba; see there why
they exist and why they give the same bits). numpy's own reductions (``sum``) are not used
for sums anywhere here: their pairwise order would change the last bits.

:class:`SlotTable` is the dense (behaviors x ticks) view of a supersede live set, which the
analyzers use for attribution, statistics and Shapley values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..fusion import FuseContext
from ..vote import Vote


@dataclass
class SlotTable:
    """One effector's vote slots at each tick, with one slot per behavior (supersede):
    ``value[j, i]``, ``priority[j, i]``, ``arrival[j, i]`` describe the vote behavior ``j``
    holds at tick ``i``, and ``live[j, i]`` whether it is live then. Rows are in behavior-name
    order, the summation order. ``src[j, i]`` is the row of that vote in the log's votes,
    which are in ``(arrival_ns, seq)`` order, so a larger ``src`` is a later arrival."""

    effector: str
    behaviors: list[str]
    ticks: np.ndarray
    value: np.ndarray
    priority: np.ndarray
    arrival: np.ndarray
    live: np.ndarray
    src: np.ndarray  # row of each slot's vote in the VoteArrays
    seq_of_rows: np.ndarray

    def seq(self, cols: np.ndarray) -> np.ndarray:
        """``seq`` of the slots' votes at the given tick columns."""
        return np.asarray(self.seq_of_rows[self.src[:, cols]])


@dataclass
class LiveTable:
    """One effector's live sets at a block of ticks, in CSR form: the live votes at tick
    ``ticks[i]`` are the rows ``rows[start[i]:start[i+1]]`` of the vote columns, in summation
    order. The columns (``behavior``: a row of ``behaviors``, which are in name order;
    ``value``, ``priority``, ``lifetime``, ``cast``, ``arrival``, ``seq``) hold the effector's
    votes in ``(arrival, seq)`` order, so a larger row is a later arrival. ``p_max``, ``lo``,
    ``hi`` are the fusion context's."""

    effector: str
    behaviors: list[str]
    ticks: np.ndarray
    start: np.ndarray
    rows: np.ndarray
    behavior: np.ndarray
    value: np.ndarray
    priority: np.ndarray
    lifetime: np.ndarray
    cast: np.ndarray
    arrival: np.ndarray
    seq: np.ndarray
    p_max: float
    lo: float = -np.inf
    hi: float = np.inf
    _votes: dict[int, Vote] = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return len(self.ticks)

    def vote(self, row: int) -> Vote:
        """The :class:`Vote` of a row (built once)."""
        v = self._votes.get(row)
        if v is None:
            v = Vote(self.behaviors[int(self.behavior[row])], self.effector,
                     float(self.value[row]), float(self.priority[row]),
                     int(self.lifetime[row]), int(self.cast[row]), int(self.arrival[row]),
                     int(self.seq[row]))  # fmt: skip
            self._votes[row] = v
        return v

    def live(self, i: int, include: np.ndarray | None = None) -> list[Vote]:
        """The live votes at tick ``i`` (of the included behaviors), in summation order."""
        rows = self.rows[self.start[i] : self.start[i + 1]].tolist()
        if include is not None:
            rows = [r for r in rows if include[self.behavior[r]]]
        return [self.vote(r) for r in rows]

    def context(self, i: int, state: dict[str, Any]) -> FuseContext:
        return FuseContext(int(self.ticks[i]), self.p_max, self.effector, self.lo, self.hi,
                           state)  # fmt: skip


class LiveWalker:
    """The live-set bookkeeping of :class:`~bbs_replay.fusion.LiveSet`, compiled, block by
    block: :meth:`table` gives the :class:`LiveTable` of the next ticks and keeps the held
    votes for the block after. ``supersede`` and ``consume_once`` as in ``LiveSet``.
    ``columns`` may hold several effectors' votes: ``rows`` (default: all) are this
    effector's, in ``(arrival, seq)`` order, as are the columns."""

    def __init__(
        self,
        effector: str,
        behaviors: list[str],
        columns: dict[str, np.ndarray],
        rows: np.ndarray | None = None,
        *,
        p_max: float,
        lo: float,
        hi: float,
        supersede: bool,
        consume_once: bool,
    ) -> None:
        self.effector, self.behaviors = effector, behaviors
        self.cols = {k: np.ascontiguousarray(v) for k, v in columns.items()}
        n = len(self.cols["arrival"])
        self.sel = np.arange(n, dtype=np.int64) if rows is None else np.ascontiguousarray(
            rows, dtype=np.int64)  # fmt: skip
        self.p_max, self.lo, self.hi = p_max, lo, hi
        self.supersede, self.consume_once = supersede, consume_once
        self.k = 0
        self.slots = np.full(len(behaviors), -1, dtype=np.int64)
        self.queue = np.empty((len(behaviors), 16), dtype=np.int64)
        self.qn = np.zeros(len(behaviors), dtype=np.int64)

    def table(self, ticks: np.ndarray) -> LiveTable:
        from . import kernels

        c = self.cols
        t = np.ascontiguousarray(ticks, dtype=np.int64)
        if self.supersede:
            start, rows, self.k = kernels.live_supersede(
                t, self.sel, c["arrival"], c["lifetime"], c["behavior"], self.k, self.slots,
                self.consume_once)  # fmt: skip
        else:
            start, rows, self.k, self.queue = kernels.live_every(
                t, self.sel, c["arrival"], c["lifetime"], c["behavior"], self.k, self.queue,
                self.qn, self.consume_once, -1)  # fmt: skip
        return LiveTable(self.effector, self.behaviors, t, start, rows, c["behavior"],
                         c["value"], c["priority"], c["lifetime"], c["cast"], c["arrival"],
                         c["seq"], self.p_max, self.lo, self.hi)  # fmt: skip


@dataclass
class BlockOut:
    """Where a batch form writes its answer for the ticks of a block: the policy's value
    before the idle rule and the clamp (any value at idle ticks), the mode, the live count,
    the behavior row of the named winner (-1 for none), and ``defer``: ticks the form leaves
    to the per-tick policy."""

    raw: np.ndarray
    mode: np.ndarray
    n_live: np.ndarray
    winner: np.ndarray
    defer: np.ndarray

    @classmethod
    def empty(cls, n: int) -> BlockOut:
        return cls(np.empty(n), np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int64),
                   np.empty(n, dtype=np.int64), np.zeros(n, dtype=bool))  # fmt: skip


class WalkFn(Protocol):
    """A batch form fused with the live-set walk: fuse the next ``ticks`` of ``walker``
    straight from the votes it holds, without a :class:`LiveTable`, advance the walker
    exactly as ``walker.table(ticks)`` would, and return True; or return False with the
    walker as it was, and the engine builds the table and calls the policy's ``batch``
    (e.g. for a block with a tick to defer, or a walk the form does not serve). It must give
    the bits of ``batch``."""

    def __call__(
        self,
        walker: LiveWalker,
        ticks: np.ndarray,
        include: np.ndarray,
        state: dict[str, Any],
        out: BlockOut,
        /,
    ) -> bool: ...


class BatchFn(Protocol):
    """A policy's batch form: fuse every tick of ``table``, counting only the behaviors
    where ``include`` (a bool per behavior row) is true, into ``out``. ``state`` is the
    caller's dict for this effector and run (carried from block to block), as ``ctx.state``
    is for the per-tick form."""

    def __call__(
        self, table: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut, /
    ) -> None: ...




def override_key(live: np.ndarray, priority: np.ndarray, key: np.ndarray, p_max: float) -> Any:
    """The override rule of design §2, vectorized (the scalar one is
    :func:`bbs_replay.fusion.top_vote`): where a live vote has ``priority == p_max`` its
    ``key`` (a row in ``(arrival, seq)`` order), else -1. The override vote is the one of
    largest key; no key >= 0 means no override."""
    return np.where(live & (priority == p_max), key, -1)


def np_bound(x: np.ndarray, lo: Any, hi: Any) -> np.ndarray:
    """:func:`bbs_replay.fusion.bound`, elementwise, by the same strict comparisons."""
    return np.where(x < lo, lo, np.where(x > hi, hi, x))




# --------------------------------------------------------------------------- the built-ins


def _args(t: LiveTable, include: np.ndarray) -> tuple[np.ndarray, ...]:
    return t.start, t.rows, t.behavior, t.value


def _outs(out: BlockOut) -> tuple[np.ndarray, ...]:
    return out.raw, out.mode, out.n_live, out.winner, out.defer


def weighted_batch(t: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut) -> None:
    """``weighted`` (and ``weighted_accumulate``, ``consume_once``: the same rule on their own
    live sets)."""
    from . import kernels

    kernels.weighted(*_args(t, include), t.priority, include, t.p_max, *_outs(out))


def weighted_walk(
    w: LiveWalker, ticks: np.ndarray, include: np.ndarray, state: dict[str, Any], out: BlockOut
) -> bool:
    """``weighted``'s walk form (see ``kernels.weighted_every`` why), for the walks without
    supersede; the held votes are advanced on copies and kept only when no tick of the
    block is deferred (then the block goes the table's way, from the same state)."""
    if w.supersede:
        return False
    from . import kernels

    c = w.cols
    t = np.ascontiguousarray(ticks, dtype=np.int64)
    qn = w.qn.copy()
    k, queue = kernels.weighted_every(
        t, w.sel, c["arrival"], c["lifetime"], c["behavior"], c["value"], c["priority"],
        include, w.p_max, w.k, w.queue.copy(), qn, w.consume_once, *_outs(out))  # fmt: skip
    if out.defer.any():
        return False
    w.k, w.queue, w.qn = k, queue, qn
    return True


def rate_normalized_batch(
    t: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut
) -> None:
    from . import kernels

    kernels.rate_normalized(*_args(t, include), t.priority, include, t.p_max,
                            len(t.behaviors), *_outs(out))  # fmt: skip


def plain_mean_batch(
    t: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut
) -> None:
    from . import kernels

    kernels.plain_mean(*_args(t, include), include, *_outs(out))


def priority_wta_batch(
    t: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut
) -> None:
    from . import kernels

    kernels.priority_wta(*_args(t, include), t.priority, include, t.p_max, *_outs(out))


def wta_incumbent_batch(
    t: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut
) -> None:
    """The incumbent is kept in ``state`` as a behavior row, from block to block."""
    from . import kernels

    inc = np.array([state.get("incumbent_row", -1)], dtype=np.int64)
    kernels.wta_incumbent(*_args(t, include), t.priority, include, t.p_max, inc, *_outs(out))
    state["incumbent_row"] = int(inc[0])


def weighted_median_batch(
    t: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut
) -> None:
    from . import kernels

    kernels.weighted_median(*_args(t, include), t.priority, include, t.p_max, *_outs(out))


def decay_batch(tau_ns: int) -> BatchFn:
    """``decay`` with time constant ``tau_ns``."""

    def batch(t: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut) -> None:
        from . import kernels

        kernels.decay(*_args(t, include), t.priority, t.arrival, t.ticks, include, t.p_max,
                      int(tau_ns), *_outs(out))  # fmt: skip

    return batch


def damn_batch(step: float, sigma: float, max_candidates: int) -> BatchFn:
    """``damn`` with candidate spacing ``step`` and kernel width ``sigma``."""

    def batch(t: LiveTable, include: np.ndarray, state: dict[str, Any], out: BlockOut) -> None:
        from . import kernels

        kernels.damn(*_args(t, include), t.priority, include, t.p_max, float(t.lo),
                     float(t.hi), float(step), float(sigma), int(max_candidates),
                     *_outs(out))  # fmt: skip

    return batch
