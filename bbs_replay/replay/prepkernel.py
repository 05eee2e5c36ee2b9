"""The compiled pass of :func:`bbs_replay.replay.prepare.group_rows` (numba). Imported lazily.

Why a hand-written fast path: grouping a million votes' rows by a small integer code was a
stable ``argsort`` (about 10 ms each, three per prepared log); a counting sort gives the same
order (rows of each code in increasing order, codes in increasing order) in two linear
passes.
"""

from __future__ import annotations

from numba import njit

from bbs_replay.jitcache import ensure_cache_dir

ensure_cache_dir(__file__)  # before the kernels: see bbs_replay/jitcache.py


@njit(cache=True, nogil=True)
def counting_order(codes, counts, order):  # type: ignore[no-untyped-def]
    """``order``: the rows of ``codes`` stably sorted by code (``argsort(kind="stable")``'s
    answer), ``counts`` (zeroed, one per code) the rows per code. Returns False, with
    ``order`` unspecified, if a code lies outside ``[0, len(counts))``."""
    n = codes.shape[0]
    m = counts.shape[0]
    for i in range(n):
        c = codes[i]
        if c < 0 or c >= m:
            return False
        counts[c] += 1
    pos = counts.copy()
    acc = 0
    for c in range(m):
        k = pos[c]
        pos[c] = acc
        acc += k
    for i in range(n):
        c = codes[i]
        order[pos[c]] = i
        pos[c] += 1
    return True
