"""Policies' vectorized forms: fusion of many ticks at once over a slot table.

With one slot per behavior (supersede) and lifetimes, the live set of every tick is a column
of a (behaviors x ticks) :class:`SlotTable`, which the batch engine
(``bbs_replay.replay.batch``) gathers from a log. A policy's batch form fuses blocks of its
columns and must give the bits of its per-tick ``fuse``: for ``weighted`` the sums run row by
row in behavior-name order, the scalar loop's order. numpy's own reductions (``sum``) are not
used for the sums: their pairwise order would change the last bits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..records import Mode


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
class BlockOut:
    """Where a batch form writes its answer for a block of ticks: the unclamped value, the
    mode, the live count and the row of the named winner (-1 for none), per tick."""

    raw: np.ndarray
    mode: np.ndarray
    n_live: np.ndarray
    winner_row: np.ndarray


class BatchFn(Protocol):
    def __call__(
        self,
        table: SlotTable,
        cols: slice,
        p_max: float,
        include: np.ndarray | None,
        out: BlockOut,
        /,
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


def weighted_block(
    table: SlotTable,
    cols: slice,
    p_max: float,
    include: np.ndarray | None,
    out: BlockOut,
) -> None:
    """``weighted`` over the ticks ``cols`` of a slot table, bit-identical to the scalar
    policy. ``include`` (a bool per behavior) fuses as if only those behaviors had voted."""
    val, pri = table.value[:, cols], table.priority[:, cols]
    live = table.live[:, cols] if include is None else table.live[:, cols] & include[:, None]
    n = val.shape[1]
    nb = val.shape[0]

    # 1. override: the live p_max vote with the largest (arrival, seq)
    key = override_key(live, pri, table.src[:, cols], p_max)
    any_over = (key >= 0).any(axis=0)
    over_val = np.zeros(n)
    hit = np.flatnonzero(any_over)
    if hit.size:  # only the override ticks need the comparison
        w = key[:, hit].argmax(axis=0)
        out.winner_row[cols][hit] = w
        over_val[hit] = val[w, hit]

    # 2. fused / 3. fallback: sums row by row in behavior order, as the scalar loop adds
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # NaN: see the engine
        pos = live & (pri > 0.0)
        pv = np.where(pos, pri * val, 0.0)
        pw = np.where(pos, pri, 0.0)
        lv = np.where(live, val, 0.0)
        num = np.zeros(n)
        den = np.zeros(n)
        tot = np.zeros(n)
        for j in range(nb):  # in place, row after row: the scalar loop's order
            np.add(num, pv[j], out=num)
            np.add(den, pw[j], out=den)
            np.add(tot, lv[j], out=tot)
        # The bounds may come from numpy's reductions: of equal minima only 0.0 and -0.0 differ
        # in bits, and a mean of values >= ±0 is never < 0 (nor one of values <= ±0 > 0), so a
        # zero bound never changes the result.
        lo_p = np.where(pos, val, math.inf).min(axis=0, initial=math.inf)
        hi_p = np.where(pos, val, -math.inf).max(axis=0, initial=-math.inf)
        lo_a = np.where(live, val, math.inf).min(axis=0, initial=math.inf)
        hi_a = np.where(live, val, -math.inf).max(axis=0, initial=-math.inf)
        nl = live.sum(axis=0).astype(np.int64)
        has_pos = den > 0.0
        fused = np_bound(num / den, lo_p, hi_p)
        mean = np_bound(tot / nl, lo_a, hi_a)
    md = np.full(n, int(Mode.IDLE), dtype=np.int8)
    md[nl > 0] = int(Mode.FALLBACK)
    md[has_pos] = int(Mode.FUSED)
    md[any_over] = int(Mode.OVERRIDE)
    out.raw[cols] = np.where(any_over, over_val, np.where(has_pos, fused, mean))
    out.mode[cols] = md
    out.n_live[cols] = nl
