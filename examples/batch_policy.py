"""A user's policy with a batch form (docs/policies.md, "A batch form for your own policy").

``loudest`` is the per-tick rule; ``loudest_batch`` fuses a whole block of ticks from a
``LiveTable`` with a numba kernel and gives the same bits, so ``bbs replay`` and ``bbs report``
run it compiled: ``bbs replay run.mcap --policy examples/batch_policy.py:LOUDEST``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit

from bbs_replay import FuseContext, Policy, Vote
from bbs_replay.policies.batch import BlockOut, LiveTable


def loudest(live: Sequence[Vote], ctx: FuseContext) -> float | None:
    """the vote of largest magnitude wins (the first of equal ones, in summation order)"""
    return max(live, key=lambda v: abs(v.value)).value if live else None


# (no cache=True here: numba's cache finds a module again by its name, and a module loaded
# from a path gets a name of bbs's making; in an importable package of yours, cache it)
@njit
def _loudest(start, rows, behavior, value, include, raw, mode, n_live, winner, defer):  # type: ignore[no-untyped-def]
    for i in range(start.shape[0] - 1):
        best, m = -1, 0
        for e in range(start[i], start[i + 1]):  # the tick's live votes, in summation order
            r = rows[e]
            if not include[behavior[r]]:
                continue
            m += 1
            if best < 0 or abs(value[r]) > abs(value[best]):
                best = r
        n_live[i], winner[i], defer[i] = m, -1, False
        if best < 0:
            mode[i], raw[i] = 4, 0.0  # IDLE: the engine applies the idle rule
        else:
            mode[i], raw[i] = 1, value[best]  # FUSED, as Policy.run makes of a plain float


def loudest_batch(table: LiveTable, include: np.ndarray, state: dict[str, Any],
                  out: BlockOut) -> None:  # fmt: skip
    _loudest(table.start, table.rows, table.behavior, table.value, include,
             out.raw, out.mode, out.n_live, out.winner, out.defer)  # fmt: skip


LOUDEST = Policy("loudest", loudest, "the vote of largest magnitude wins", batch=loudest_batch)
