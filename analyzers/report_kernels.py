"""Compiled passes of the report's per-effector statistics (numba). Imported lazily.

Why hand-written fast paths: each of these replaced numpy code that made several full
(behaviors x ticks) temporaries (``np.where``, products, casts, fancy-index copies) and
reduced them again, or a whole table built only to be summed; at a million votes that was
about a third of ``build_report``. Each kernel does the same IEEE operations in the same
order as the numpy form it replaces, so the figures keep their bits; the tests compare
every kernel with that form (``tests/test_report_kernels.py``). The order they rely on
(numpy's, checked there):

- a sum over the behaviors of a C-ordered (behaviors x ticks) array is, per tick, ``+0.0``
  then each behavior's term in row order, when there are two ticks or more (with one tick
  numpy may sum pairwise: the callers keep numpy then);
- a sum over the ticks of an F-ordered (behaviors x ticks) array (the ``.T`` of a
  (ticks x behaviors) table) is ``+0.0`` then each tick's term in tick order, when there
  are two behaviors or more (with one, the row is contiguous and numpy sums pairwise);
- ``max``/``min`` over the behaviors propagate NaN and, among equal values (``0.0`` and
  ``-0.0``), keep the later row.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bbs_replay.jitcache import ensure_cache_dir
from bbs_replay.policies.kernels import enqueue

ensure_cache_dir(__file__)  # before the kernels: see bbs_replay/jitcache.py

DBL_MAX = np.finfo(np.float64).max


@njit(cache=True, nogil=True, error_model="numpy")  # x / 0.0 is inf or NaN, as numpy's
def disagreement(live, pri, val, conflict, std, rng):  # type: ignore[no-untyped-def]
    """``effector_stats.disagreement`` (its numpy form) in one pass over the ticks of a slot
    table: per tick the counted votes (positive priorities, else every live vote), whether
    two or more are counted, the weighted standard deviation and the range of their
    values."""
    nb, n = live.shape
    for i in range(n):
        anypos = False
        for j in range(nb):
            if live[j, i] and pri[j, i] > 0.0:
                anypos = True
        cnt = 0
        sw = 0.0
        swx = 0.0
        hi = -math.inf
        lo = math.inf
        for j in range(nb):
            lv = live[j, i]
            pos = lv and pri[j, i] > 0.0
            c = pos if anypos else lv
            w = (pri[j, i] if pos else 0.0) if anypos else (1.0 if lv else 0.0)
            x = val[j, i]
            cnt += 1 if c else 0
            sw += w
            swx += w * x
            xh = x if c else -math.inf
            xl = x if c else math.inf
            # np.maximum / np.minimum: NaN propagates; of equal values the later one
            if hi == hi and not (xh == xh and hi > xh):
                hi = xh
            if lo == lo and not (xl == xl and lo < xl):
                lo = xl
        mean = swx / sw
        var = 0.0
        for j in range(nb):
            lv = live[j, i]
            pos = lv and pri[j, i] > 0.0
            w = (pri[j, i] if pos else 0.0) if anypos else (1.0 if lv else 0.0)
            d = val[j, i] - mean
            var += w * (d * d)
        var = var / sw
        if var != var:  # np.nan_to_num
            var = 0.0
        elif var == math.inf:
            var = DBL_MAX
        elif var == -math.inf:
            var = -DBL_MAX
        var = var if var >= 0.0 else 0.0  # np.maximum(var, 0.0) (keeps -0.0)
        std[i] = math.sqrt(var)
        rng[i] = hi - lo if cnt > 0 else 0.0
        conflict[i] = cnt >= 2


@njit(cache=True, nogil=True)
def leaders(weight, out):  # type: ignore[no-untyped-def]
    """``effector_stats.leaders``: per tick the first row of the largest weight when that
    is > 0 (``argmax``, which a NaN wins, and ``max``, which a NaN makes NaN), else -1."""
    nb, n = weight.shape
    for i in range(n):
        m = weight[0, i]
        a = 0
        nan = m != m
        for j in range(1, nb):
            x = weight[j, i]
            if x != x:
                nan = True
            elif x > m:
                m = x
                a = j
        out[i] = a if (not nan and m > 0.0) else -1


@njit(cache=True, nogil=True)
def equation1_every_totals(  # type: ignore[no-untyped-def]
    ticks, sel, arrival, lifetime, behavior, priority, p_max, consume, insel, npres, share,
    counted,
):
    """The seed claim's per-behavior totals under a live set without supersede (every live
    vote counts; ``consume``: each at the first tick at or after its arrival), over the
    ticks where ``insel``: ticks where the behavior had a live vote (``npres``), the sum of
    its Equation-1 shares in tick order (``share``) and of its live votes (``counted``).
    Returns the number of selected idle ticks. The walk is ``kernels.live_every``'s and the
    shares ``kernels.equation1_shares``', without the live table and the (ticks x
    behaviors) matrices."""
    n = ticks.shape[0]
    nv = sel.shape[0]
    nb = npres.shape[0]
    queue = np.empty((nb, 16), dtype=np.int64)
    qn = np.zeros(nb, dtype=np.int64)
    cnt = np.zeros(max(1, nb), dtype=np.int64)
    cpos = np.zeros(max(1, nb), dtype=np.int64)
    psum = np.zeros(max(1, nb))
    k = 0
    idle = 0
    for i in range(n):
        t = ticks[i]
        while k < nv and arrival[sel[k]] <= t:
            r = sel[k]
            j = behavior[r]
            queue = enqueue(queue, qn, j, r)
            k += 1
        tot = 0
        npos = 0
        top = -1
        for j in range(nb):
            m = 0
            cp = 0
            ps = 0.0
            for q in range(qn[j]):
                r = queue[j, q]
                if consume or t < arrival[r] + lifetime[r]:
                    queue[j, m] = r
                    m += 1
                    p = priority[r]
                    if p > 0.0:
                        cp += 1
                        ps += p
                    if p == p_max and r > top:
                        top = r
            qn[j] = 0 if consume else m
            cnt[j] = m
            cpos[j] = cp
            psum[j] = ps
            tot += m
            npos += cp
        if not insel[i]:
            continue
        if tot == 0:
            idle += 1
            continue
        den = 0.0
        for j in range(nb):
            den += psum[j]
        win = behavior[top] if top >= 0 else -1
        for j in range(nb):
            if cnt[j] == 0:
                continue
            npres[j] += 1
            counted[j] += cnt[j]
            if top >= 0:
                w = 1.0 if j == win else 0.0
            elif npos > 0:
                w = psum[j] / den if cpos[j] > 0 else 0.0
            else:
                w = cnt[j] / tot
            share[j] += w
    return idle


@njit(cache=True, nogil=True)
def tick_totals(  # type: ignore[no-untyped-def]
    live, count, weight, override, suppressed, insel, npres, cnt, wsum, nover, nsupp
):
    """Per behavior row over the ticks where ``insel``: ticks live, votes counted, the sum
    of the weights in tick order (from +0.0, as numpy sums an F-ordered weight row),
    override and suppressed ticks. Returns the selected ticks where no vote was counted."""
    nb, n = live.shape
    idle = 0
    for i in range(n):
        if not insel[i]:
            continue
        tot = 0
        for j in range(nb):
            npres[j] += 1 if live[j, i] else 0
            c = count[j, i]
            cnt[j] += c
            tot += c
            wsum[j] += weight[j, i]
            nover[j] += 1 if override[j, i] else 0
            nsupp[j] += 1 if suppressed[j, i] else 0
        idle += 1 if tot == 0 else 0
    return idle
