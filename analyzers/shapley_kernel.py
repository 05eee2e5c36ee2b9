"""The compiled kernel of exact Shapley values for ``weighted`` over a slot table.

Why a hand-written fast path: with ``n`` behaviors each tick has ``2^n`` coalitions; numpy
builds them as (coalitions x ticks) temporaries, block by block, and spends most of its time
allocating and reading them back. This kernel walks the ticks once and keeps one tick's
coalitions in a few small arrays. Each coalition's output is Equation 1 exactly as the
replayer computes it (the sums of a coalition are those of its members in behavior order:
built by doubling, ``S | {j}`` from ``S`` for the highest member ``j``, they add the same
terms in the same order as the scalar loop; then the bounds, the override, the idle rule
and the clamp), so ``out(all)`` is the replayed output to the bit. Imported lazily.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bbs_replay.jitcache import ensure_cache_dir
from bbs_replay.policies.kernels import clamp  # the replayer's own, so the same bits

ensure_cache_dir(__file__)  # before the kernels: see bbs_replay/jitcache.py


@njit(cache=True, nogil=True)
def shapley_weighted(live, priority, value, src, p_max, lo, hi, fixed, first, weights, phi,
                     loo):
    """``phi[j, i]``: behavior ``j``'s Shapley value of the closeness game at tick ``i``
    (``w(S) = -|out(S) - out(all)|``); ``weights[s] = s! (n-s-1)! / n!``. ``fixed``: the
    idle rule is a fixed value (``first``, clamped), else hold (``first`` before any).
    ``loo[j, i]``: ``|out(all) - out(all without j)|``, the leave-one-out distance (the
    coalition without ``j`` is one of those fused here: no second pass for it)."""
    nb, n = live.shape
    k = 1 << nb
    num = np.zeros(k)
    den = np.zeros(k)
    tot = np.zeros(k)
    cnt = np.zeros(k, dtype=np.int64)
    lo_p = np.empty(k)
    hi_p = np.empty(k)
    lo_a = np.empty(k)
    hi_a = np.empty(k)
    best = np.empty(k, dtype=np.int64)
    bval = np.zeros(k)
    out = np.empty(k)
    held = np.full(k, first)
    dist = np.empty(k)
    size = np.zeros(k, dtype=np.int64)
    for s in range(1, k):
        size[s] = size[s & (s - 1)] + 1
    wsz = np.empty(k)
    for s in range(k):
        wsz[s] = weights[size[s]]
    sidx = without_index(nb)
    for i in range(n):
        lo_p[0] = math.inf
        hi_p[0] = -math.inf
        lo_a[0] = math.inf
        hi_a[0] = -math.inf
        best[0] = -1
        for j in range(nb):
            h = 1 << j
            is_live = live[j, i]
            p = priority[j, i]
            x = value[j, i]
            pos = is_live and p > 0.0
            key = src[j, i] if (is_live and p == p_max) else -1
            if not is_live:  # j adds nothing at this tick: S | {j} is S
                num[h : 2 * h] = num[:h]
                den[h : 2 * h] = den[:h]
                lo_p[h : 2 * h] = lo_p[:h]
                hi_p[h : 2 * h] = hi_p[:h]
                tot[h : 2 * h] = tot[:h]
                cnt[h : 2 * h] = cnt[:h]
                lo_a[h : 2 * h] = lo_a[:h]
                hi_a[h : 2 * h] = hi_a[:h]
                best[h : 2 * h] = best[:h]
                bval[h : 2 * h] = bval[:h]
                continue
            px = p * x
            for q in range(h):
                s = h + q
                if pos:
                    num[s] = num[q] + px
                    den[s] = den[q] + p
                    lo_p[s] = x if x < lo_p[q] else lo_p[q]
                    hi_p[s] = x if x > hi_p[q] else hi_p[q]
                else:
                    num[s] = num[q]
                    den[s] = den[q]
                    lo_p[s] = lo_p[q]
                    hi_p[s] = hi_p[q]
                tot[s] = tot[q] + x
                cnt[s] = cnt[q] + 1
                lo_a[s] = x if x < lo_a[q] else lo_a[q]
                hi_a[s] = x if x > hi_a[q] else hi_a[q]
                if key > best[q]:
                    best[s] = key
                    bval[s] = x
                else:
                    best[s] = best[q]
                    bval[s] = bval[q]
        for s in range(k):
            if cnt[s] == 0:
                y = math.nan
            elif best[s] >= 0:
                y = bval[s]
            elif den[s] > 0.0:
                y = clamp(num[s] / den[s], lo_p[s], hi_p[s])
            else:
                y = clamp(tot[s] / cnt[s], lo_a[s], hi_a[s])
            if y != y:  # idle (or a value the live effector refuses: idle too)
                out[s] = first if fixed else held[s]
            else:
                out[s] = clamp(y, lo, hi)
                held[s] = out[s]
        grand = out[k - 1]
        for s in range(k):
            dist[s] = abs(out[s] - grand)
        for j in range(nb):
            loo[j, i] = dist[k - 1 - (1 << j)]
        phi_grouped(dist, wsz, sidx, phi, i)
        num[0] = 0.0
        den[0] = 0.0
        tot[0] = 0.0
        cnt[0] = 0


@njit(cache=True, nogil=True)
def without_index(nb):
    """``out[m, j]``: the ``m``-th coalition (in increasing order) without behavior ``j``
    (bit ``j`` clear), ``(2^(nb-1), nb)``."""
    half = (1 << nb) >> 1
    out = np.empty((half, max(nb, 1)), dtype=np.int64)
    for m in range(half):
        for j in range(nb):
            out[m, j] = ((m >> j) << (j + 1)) | (m & ((1 << j) - 1))
    return out


@njit(cache=True, nogil=True)
def phi_plain(dist, weights, size, phi, i):
    """``phi[j, i] = sum over S without j, in increasing order, of w(|S|) (dist[S] -
    dist[S + j])``, one behavior after the other: the form :func:`phi_grouped` replaces
    (kept for the tests)."""
    k = dist.shape[0]
    nb = phi.shape[0]
    for j in range(nb):
        h = 1 << j
        acc = 0.0
        for base in range(0, k, 2 * h):  # the coalitions without j: bit j clear
            for s in range(base, base + h):
                acc += weights[size[s]] * (dist[s] - dist[s + h])
        phi[j, i] = acc


@njit(cache=True, nogil=True, inline="always")
def phi_grouped(dist, wsz, sidx, phi, i):
    """:func:`phi_plain`'s sums (``wsz[S] = w(|S|)``, ``sidx`` from :func:`without_index`),
    four behaviors at a time. Why: each behavior's sum is a chain of dependent additions
    (their order fixed, for the bits), so one chain at a time waited on the adder's latency;
    four independent chains in registers overlap. Each adds the same terms in the same
    order as before."""
    nb = phi.shape[0]
    half = sidx.shape[0]
    j0 = 0
    while j0 + 4 <= nb:
        h0 = 1 << j0
        h1 = h0 << 1
        h2 = h0 << 2
        h3 = h0 << 3
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for m in range(half):
            s0 = sidx[m, j0]
            s1 = sidx[m, j0 + 1]
            s2 = sidx[m, j0 + 2]
            s3 = sidx[m, j0 + 3]
            a0 += wsz[s0] * (dist[s0] - dist[s0 + h0])
            a1 += wsz[s1] * (dist[s1] - dist[s1 + h1])
            a2 += wsz[s2] * (dist[s2] - dist[s2 + h2])
            a3 += wsz[s3] * (dist[s3] - dist[s3 + h3])
        phi[j0, i] = a0
        phi[j0 + 1, i] = a1
        phi[j0 + 2, i] = a2
        phi[j0 + 3, i] = a3
        j0 += 4
    while j0 + 2 <= nb:
        h0 = 1 << j0
        h1 = h0 << 1
        a0 = 0.0
        a1 = 0.0
        for m in range(half):
            s0 = sidx[m, j0]
            s1 = sidx[m, j0 + 1]
            a0 += wsz[s0] * (dist[s0] - dist[s0 + h0])
            a1 += wsz[s1] * (dist[s1] - dist[s1 + h1])
        phi[j0, i] = a0
        phi[j0 + 1, i] = a1
        j0 += 2
    if j0 < nb:
        h0 = 1 << j0
        a0 = 0.0
        for m in range(half):
            s0 = sidx[m, j0]
            a0 += wsz[s0] * (dist[s0] - dist[s0 + h0])
        phi[j0, i] = a0
