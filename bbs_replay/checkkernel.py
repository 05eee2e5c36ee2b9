"""The vote checks of :func:`bbs_replay.logcheck.check_log` in one compiled pass (numba).

Why a hand-written fast path: the numpy form is five passes over the vote columns, each with
a temporary mask and an ``argmax`` for its example (about 0.01 s per million votes, at the
end of every ``load()``, when nothing else runs); this is one pass, about 1 ms. It gives the
same counts and the same first rows (the tests compare both forms on random columns). Used
for large frames only (:data:`logcheck.KERNEL_ROWS`); imported lazily, so a small log's
check never loads numba, and cached on disk like the other kernels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bbs_replay.jitcache import ensure_cache_dir

ensure_cache_dir(__file__)  # before the kernels: see bbs_replay/jitcache.py

@njit(cache=True, nogil=True)
def vote_checks(value, prio, life, seq, arr, cast, p_max, max_ns):  # type: ignore[no-untyped-def]
    """Per check (vote_value, vote_priority, vote_lifetime, vote_seq, vote_times, in this
    order): how many votes break it, and the first that does (0
    when none): a value that is not finite; a priority outside [0, ``p_max``] (NaN
    included); a lifetime <= 0 or > ``max_ns``; a seq not above the previous vote's (the
    vote with the smaller or equal seq is the one named); an arrival before the cast."""
    n = value.shape[0]
    counts = np.zeros(5, dtype=np.int64)
    first = np.full(5, -1, dtype=np.int64)
    for i in range(n):
        if not math.isfinite(value[i]):
            counts[0] += 1
            if first[0] < 0:
                first[0] = i
        p = prio[i]
        if not (p >= 0.0 and p <= p_max):
            counts[1] += 1
            if first[1] < 0:
                first[1] = i
        if life[i] <= 0 or life[i] > max_ns:
            counts[2] += 1
            if first[2] < 0:
                first[2] = i
        if i > 0 and seq[i] <= seq[i - 1]:
            counts[3] += 1
            if first[3] < 0:
                first[3] = i
        if arr[i] < cast[i]:
            counts[4] += 1
            if first[4] < 0:
                first[4] = i
    for k in range(5):
        if first[k] < 0:
            first[k] = 0
    return counts, first


def frozen(a: np.ndarray) -> np.ndarray:
    """``a`` as the kernel takes it (contiguous, read-only: one compiled overload for the
    frames' zero-copy arrays and copies alike)."""
    out = np.ascontiguousarray(a).view()
    out.flags.writeable = False
    return out


def warm_up() -> None:
    """Load the cached kernel (its first call), with the argument types of the real ones."""
    f = frozen(np.zeros(0, dtype=np.float64))
    i = frozen(np.zeros(0, dtype=np.int64))
    vote_checks(f, f, i, i, i, i, 100.0, 1)
