"""Compiled kernels (numba) of the built-in policies and of the live-set bookkeeping.

Why a hand-written fast path: a per-tick Python loop re-fuses about 0.3M votes/s, numpy's
reductions add in pairwise order (other bits than the scalar loop), and numpy's ``exp`` is
not libm's. These kernels are the per-tick code of ``builtin.py`` written again, statement
for statement, in compiled form: the same live sets in the same summation order (behavior,
arrival, seq), the same IEEE operations in the same order, ``math.exp`` from the same libm
(numba calls it; checked bit for bit by the tests), Python's ``min``/``max``/tuple rules
spelled out. So they give the bits of the per-tick policies, which the property tests check
for every policy, live rule and block size. Where a kernel cannot promise that (an integer
beyond 2**52 that Python would keep exact, a non-finite answer that the per-tick path turns
into an error message) it *defers* the tick: it sets ``defer[i]`` and the engine calls the
per-tick policy for that tick alone.

The module is imported lazily (by ``batch.py``), so the live runtime never loads numba.
Compiled code is cached on disk (``cache=True``): the first call in a fresh environment
compiles, later processes load it (see ``docs/benchmarks.md`` for the compile time).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bbs_replay.jitcache import ensure_cache_dir

ensure_cache_dir(__file__)  # before the kernels: see bbs_replay/jitcache.py

FUSED, OVERRIDE, FALLBACK, IDLE = 1, 2, 3, 4
EXACT = 2.0**52  # beyond this an int's float is no longer exact: defer to Python

# --------------------------------------------------------------------------- live sets


@njit(cache=True, inline="always")
def enqueue(queue, qn, j, r):
    """Row ``r`` appended to behavior ``j``'s queue of arrived votes (``queue[j, :qn[j]]``):
    the queue, a new array twice as wide when it was full. One definition for every kernel
    that walks the arrivals (here and ``analyzers/report_kernels.py``)."""
    if qn[j] == queue.shape[1]:
        grown = np.empty((queue.shape[0], 2 * queue.shape[1] + 16), dtype=np.int64)
        grown[:, : queue.shape[1]] = queue
        queue = grown
    queue[j, qn[j]] = r
    qn[j] += 1
    return queue


@njit(cache=True, nogil=True)
def live_supersede(ticks, sel, arrival, lifetime, behavior, k, slots, consume):
    """One slot per behavior: the newest arrived vote (``slots[j]``, a row or -1); live at
    ``t`` while ``t < arrival + lifetime`` (``consume``: at the first tick, then emptied).
    ``sel`` are the effector's rows of the columns, in ``(arrival, seq)`` order; ``k`` the
    next unread one. Returns the CSR ``start``, ``rows`` (behavior order) and ``k``."""
    n = ticks.shape[0]
    nv = sel.shape[0]
    nb = slots.shape[0]
    start = np.empty(n + 1, dtype=np.int64)
    rows = np.empty(max(1, n * nb), dtype=np.int64)
    e = 0
    for i in range(n):
        t = ticks[i]
        while k < nv and arrival[sel[k]] <= t:
            r = sel[k]
            slots[behavior[r]] = r
            k += 1
        start[i] = e
        for j in range(nb):
            r = slots[j]
            if r < 0:
                continue
            if consume:
                rows[e] = r
                e += 1
                slots[j] = -1
            elif t >= arrival[r] + lifetime[r]:
                slots[j] = -1
            else:
                rows[e] = r
                e += 1
    start[n] = e
    return start, rows[:e].copy(), k


@njit(cache=True, nogil=True)
def live_every(ticks, sel, arrival, lifetime, behavior, k, queue, qn, consume, cap):
    """No supersede: every held vote that is live (``consume``: each vote at the first tick
    at or after its arrival, then dropped). ``queue[j, :qn[j]]`` are behavior ``j``'s held
    rows in arrival order, so a tick's live rows come out by (behavior, arrival, seq) as
    they are read. Returns ``start``, ``rows``, ``k`` and ``queue`` (grown if it had to)."""
    n = ticks.shape[0]
    nv = sel.shape[0]
    nb = qn.shape[0]
    start = np.empty(n + 1, dtype=np.int64)
    held = 0
    for j in range(nb):
        held += qn[j]
    if cap < 0:  # a guess; the buffer doubles when it is short
        cap = n * 2 * max(held, 8)
    rows = np.empty(max(16, cap), dtype=np.int64)
    e = 0
    for i in range(n):
        t = ticks[i]
        while k < nv and arrival[sel[k]] <= t:
            r = sel[k]
            j = behavior[r]
            queue = enqueue(queue, qn, j, r)
            held += 1
            k += 1
        start[i] = e
        if e + held > rows.shape[0]:
            grown1 = np.empty(2 * rows.shape[0] + held, dtype=np.int64)
            grown1[:e] = rows[:e]
            rows = grown1
        for j in range(nb):
            m = 0
            for q in range(qn[j]):
                r = queue[j, q]
                if consume or t < arrival[r] + lifetime[r]:
                    queue[j, m] = r
                    m += 1
                    rows[e] = r
                    e += 1
            held -= qn[j] - m
            qn[j] = 0 if consume else m
        if consume:
            held = 0
    start[n] = e
    return start, rows[:e], k, queue


@njit(cache=True, nogil=True)
def slot_fill(ticks, sel, arrival, lifetime, behavior, value, priority, val, pri, arr, src,
              live):  # fmt: skip
    """The dense slot table (``SlotTable``): per behavior row ``j`` and tick, the newest
    arrived vote (before any, the behavior's first vote, not live) and whether it is live.
    ``behavior`` are rows of the table; the outputs are (behaviors x ticks)."""
    n = ticks.shape[0]
    nv = sel.shape[0]
    nb = val.shape[0]
    slots = np.full(nb, -1, dtype=np.int64)
    has = np.zeros(nb, dtype=np.bool_)
    for q in range(nv - 1, -1, -1):
        slots[behavior[sel[q]]] = sel[q]
    k = 0
    for i in range(n):
        t = ticks[i]
        while k < nv and arrival[sel[k]] <= t:
            r = sel[k]
            slots[behavior[r]] = r
            has[behavior[r]] = True
            k += 1
        for j in range(nb):
            r = slots[j]
            if r < 0:
                continue
            a = arrival[r]
            arr[j, i] = a
            val[j, i] = value[r]
            pri[j, i] = priority[r]
            src[j, i] = r
            live[j, i] = has[j] and t < a + lifetime[r]


# --------------------------------------------------------------------------- helpers


@njit(cache=True, inline="always")
def clamp(x, lo, hi):
    """``x`` within ``[lo, hi]`` (the bounds rule of fusion.bound; the Shapley kernel's too)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@njit(cache=True, inline="always")
def _gather(start, rows, i, behavior, include, buf):
    m = 0
    for e in range(start[i], start[i + 1]):
        r = rows[e]
        if include[behavior[r]]:
            buf[m] = r
            m += 1
    return m


@njit(cache=True, inline="always")
def _top(buf, m, priority, p_max):
    """fusion.top_vote: the live p_max vote of largest (arrival, seq), i.e. largest row."""
    top = -1
    for q in range(m):
        r = buf[q]
        if priority[r] == p_max and r > top:
            top = r
    return top


@njit(cache=True, inline="always")
def _plain_mean(buf, m, value):
    """fusion.plain_mean."""
    s = 0.0
    lo = math.inf
    hi = -math.inf
    for q in range(m):
        x = value[buf[q]]
        s += x
        if x < lo:
            lo = x
        if x > hi:
            hi = x
    return clamp(s / m, lo, hi)


@njit(cache=True, inline="always")
def _counted(buf, m, priority, out):
    """The votes Equation 1 combines: the positive ones, or all when none is. Returns their
    number and whether they are the positive ones."""
    c = 0
    for q in range(m):
        if priority[buf[q]] > 0.0:
            out[c] = buf[q]
            c += 1
    if c > 0:
        return c, True
    for q in range(m):
        out[q] = buf[q]
    return m, False


@njit(cache=True, inline="always")
def _finite(x):
    return abs(x) < math.inf


@njit(cache=True, inline="always")
def _bounded_values(buf, m, value):
    """builtin.bounded's range: ``min``/``max`` of the values (the first of equal ones)."""
    lo = value[buf[0]]
    hi = lo
    for q in range(1, m):
        x = value[buf[q]]
        if x < lo:
            lo = x
        if x > hi:
            hi = x
    return lo, hi


# --------------------------------------------------------------------------- Equation 1


@njit(cache=True, nogil=True)
def weighted(start, rows, behavior, value, priority, include, p_max,
             raw, mode, n_live, winner, defer):  # fmt: skip
    """builtin.weighted (and weighted_accumulate, consume_once: the same rule). One pass
    over each tick's live votes keeps every accumulator the scalar code keeps (the
    override, the positive sums and bounds, the plain mean's), each in its own order."""
    n = start.shape[0] - 1
    for i in range(n):
        m = 0
        top = -1
        num = 0.0
        den = 0.0
        lo = math.inf
        hi = -math.inf
        s = 0.0
        lo_a = math.inf
        hi_a = -math.inf
        for e in range(start[i], start[i + 1]):
            r = rows[e]
            if not include[behavior[r]]:
                continue
            m += 1
            p = priority[r]
            x = value[r]
            # selects, not branches (random priorities mispredict): adding +0.0 where p <= 0
            # leaves the sums' bits as they are (they start at +0.0 and never become -0.0)
            pos = p > 0.0
            top = r if (p == p_max and r > top) else top
            num += p * x if pos else 0.0
            den += p if pos else 0.0
            lo = x if (pos and x < lo) else lo
            hi = x if (pos and x > hi) else hi
            s += x
            lo_a = x if x < lo_a else lo_a
            hi_a = x if x > hi_a else hi_a
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            mode[i] = IDLE
            raw[i] = 0.0
        elif top >= 0:
            raw[i] = value[top]
            mode[i] = OVERRIDE
            winner[i] = behavior[top]
        elif den > 0.0:
            y = clamp(num / den, lo, hi)
            raw[i] = y
            mode[i] = FUSED
            defer[i] = not _finite(y)
        else:
            y = clamp(s / m, lo_a, hi_a)
            raw[i] = y
            mode[i] = FALLBACK
            defer[i] = not _finite(y)


@njit(cache=True, nogil=True)
def weighted_every(ticks, sel, arrival, lifetime, behavior, value, priority, include, p_max,
                   k, queue, qn, consume,
                   raw, mode, n_live, winner, defer):  # fmt: skip
    """``live_every`` and ``weighted`` in one pass, for the live sets without supersede.

    Why a second form of ``weighted``: without supersede about five times as many votes are
    live at a tick (30 here against 6), and the table form writes every tick's live rows
    and reads them back, checks every held vote's lifetime and keeps seven accumulators per
    vote. Here each tick reads the held votes in place, behavior by behavior then by arrival
    (the summation order, as ``live_every`` writes them), and keeps per vote only what the
    order-exact sums need: ``num += p*x`` and ``den += p``, for every vote: a vote of
    priority ±0 adds ±0, which leaves sums that start at +0.0 as they are (they never
    become -0.0), as ``weighted``, which skips it. So this form only serves priorities that
    are >= 0 (a log's contract): a block that holds another (NaN, negative) is declined,
    ``defer[0]`` set, and goes the table's way. What does not depend on the order (the
    override's latest row, the positive values' min and max, the count; min and max keep the
    first of equal values, in behavior order as in one pass) is kept per behavior and
    recomputed only when its held votes change, and a behavior's held votes are checked for
    expiry only once its earliest expiry has come. The plain mean of the fallback (no
    positive priority) is a second pass over the same votes, at those ticks only. Selects,
    not branches, where the outcome is random.

    ``queue``, ``qn`` and ``k`` are the walker's, advanced exactly as ``live_every``
    advances them; returns ``k`` and ``queue`` (grown if it had to)."""
    n = ticks.shape[0]
    nv = sel.shape[0]
    nb = qn.shape[0]
    never = np.iinfo(np.int64).max
    first_exp = np.full(nb, never, dtype=np.int64)
    dirty = np.ones(nb, dtype=np.bool_)
    lo_b = np.empty(nb)
    hi_b = np.empty(nb)
    top_b = np.empty(nb, dtype=np.int64)
    ok = True  # every held priority >= 0
    for j in range(nb):
        for q in range(qn[j]):
            r = queue[j, q]
            first_exp[j] = min(first_exp[j], arrival[r] + lifetime[r])
            ok &= priority[r] >= 0.0
    for i in range(n):
        t = ticks[i]
        while k < nv and arrival[sel[k]] <= t:
            r = sel[k]
            j = behavior[r]
            queue = enqueue(queue, qn, j, r)
            first_exp[j] = min(first_exp[j], arrival[r] + lifetime[r])
            ok &= priority[r] >= 0.0
            dirty[j] = True
            k += 1
        m = 0
        top = -1
        num = 0.0
        den = 0.0
        lo = math.inf
        hi = -math.inf
        for j in range(nb):
            h = qn[j]
            if not consume and t >= first_exp[j]:  # some held vote has expired
                held = 0
                fe = never
                for q in range(h):
                    r = queue[j, q]
                    e = arrival[r] + lifetime[r]
                    queue[j, held] = r
                    alive = t < e
                    fe = min(fe, e) if alive else fe
                    held += 1 if alive else 0
                qn[j] = h = held
                first_exp[j] = fe
                dirty[j] = True
            if h == 0 or not include[j]:
                continue
            if dirty[j]:
                lj = math.inf
                hj = -math.inf
                tj = -1
                for q in range(h):
                    r = queue[j, q]
                    p = priority[r]
                    x = value[r]
                    pos = p > 0.0
                    lj = x if (pos & (x < lj)) else lj
                    hj = x if (pos & (x > hj)) else hj
                    tj = r if ((p == p_max) & (r > tj)) else tj
                lo_b[j] = lj
                hi_b[j] = hj
                top_b[j] = tj
                dirty[j] = False
            m += h
            for q in range(h):
                r = queue[j, q]
                p = priority[r]
                num += p * value[r]
                den += p
            lo = lo_b[j] if lo_b[j] < lo else lo
            hi = hi_b[j] if hi_b[j] > hi else hi
            top = top_b[j] if top_b[j] > top else top
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            mode[i] = IDLE
            raw[i] = 0.0
        elif top >= 0:
            raw[i] = value[top]
            mode[i] = OVERRIDE
            winner[i] = behavior[top]
        elif den > 0.0:
            y = clamp(num / den, lo, hi)
            raw[i] = y
            mode[i] = FUSED
            defer[i] = not _finite(y)
        else:
            s = 0.0
            lo_a = math.inf
            hi_a = -math.inf
            for j in range(nb):
                if include[j]:
                    for q in range(qn[j]):
                        x = value[queue[j, q]]
                        s += x
                        lo_a = x if x < lo_a else lo_a
                        hi_a = x if x > hi_a else hi_a
            y = clamp(s / m, lo_a, hi_a)
            raw[i] = y
            mode[i] = FALLBACK
            defer[i] = not _finite(y)
        if consume:  # each vote at one tick only
            for j in range(nb):
                qn[j] = 0
                first_exp[j] = never
                dirty[j] = True
    if not ok and n:
        defer[0] = True
    return k, queue


@njit(cache=True, nogil=True)
def rate_normalized(start, rows, behavior, value, priority, include, p_max, nb,
                    raw, mode, n_live, winner, defer):  # fmt: skip
    """builtin.rate_normalized: special cases; each counted vote weighs p / (counted votes
    of its behavior), or 1 / count in the fallback; weighted_mean."""
    n = start.shape[0] - 1
    size = max(1, int((start[1:] - start[:-1]).max()) if n else 1)
    buf = np.empty(size, dtype=np.int64)
    cb = np.empty(size, dtype=np.int64)
    counts = np.zeros(max(1, nb), dtype=np.int64)
    for i in range(n):
        m = _gather(start, rows, i, behavior, include, buf)
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            mode[i] = IDLE
            raw[i] = 0.0
            continue
        top = _top(buf, m, priority, p_max)
        if top >= 0:
            raw[i] = value[top]
            mode[i] = OVERRIDE
            winner[i] = behavior[top]
            continue
        c, pos = _counted(buf, m, priority, cb)
        for q in range(c):
            counts[behavior[cb[q]]] += 1
        any_pos = False
        for q in range(c):
            if priority[cb[q]] > 0.0:
                any_pos = True
        num = 0.0
        den = 0.0
        for q in range(c):
            r = cb[q]
            s = 1.0 / counts[behavior[r]]
            w = priority[r] * s if any_pos else s
            num += w * value[r]
            den += w
        for q in range(c):
            counts[behavior[cb[q]]] = 0
        if den > 0.0:
            lo, hi = _bounded_values(cb, c, value)
            y = clamp(num / den, lo, hi)
        else:
            y = _plain_mean(cb, c, value)
        raw[i] = y
        mode[i] = FUSED if pos else FALLBACK
        defer[i] = not _finite(y)


@njit(cache=True, nogil=True)
def decay(start, rows, behavior, value, priority, arrival, ticks, include, p_max,
          tau, raw, mode, n_live, winner, defer):  # fmt: skip
    """builtin decay: special cases; weights p * exp(-(t - arrival) / tau); weighted_mean."""
    n = start.shape[0] - 1
    size = max(1, int((start[1:] - start[:-1]).max()) if n else 1)
    buf = np.empty(size, dtype=np.int64)
    cb = np.empty(size, dtype=np.int64)
    ftau = float(tau)
    for i in range(n):
        m = _gather(start, rows, i, behavior, include, buf)
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            mode[i] = IDLE
            raw[i] = 0.0
            continue
        top = _top(buf, m, priority, p_max)
        if top >= 0:
            raw[i] = value[top]
            mode[i] = OVERRIDE
            winner[i] = behavior[top]
            continue
        c, pos = _counted(buf, m, priority, cb)
        t = ticks[i]
        num = 0.0
        den = 0.0
        exact = True
        for q in range(c):
            r = cb[q]
            age = t - arrival[r]
            if age > EXACT or age < -EXACT:
                exact = False
            w = priority[r] * math.exp(float(-age) / ftau)
            num += w * value[r]
            den += w
        if den > 0.0:
            lo, hi = _bounded_values(cb, c, value)
            y = clamp(num / den, lo, hi)
        else:
            y = _plain_mean(cb, c, value)
        raw[i] = y
        mode[i] = FUSED if pos else FALLBACK
        defer[i] = not (exact and _finite(y))


# --------------------------------------------------------------------------- other arbiters


@njit(cache=True, nogil=True)
def plain_mean(start, rows, behavior, value, include,
               raw, mode, n_live, winner, defer):  # fmt: skip
    """builtin.plain_mean_policy."""
    n = start.shape[0] - 1
    buf = np.empty(max(1, int((start[1:] - start[:-1]).max()) if n else 1), dtype=np.int64)
    for i in range(n):
        m = _gather(start, rows, i, behavior, include, buf)
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            mode[i] = IDLE
            raw[i] = 0.0
            continue
        y = _plain_mean(buf, m, value)
        raw[i] = y
        mode[i] = FUSED
        defer[i] = not _finite(y)


@njit(cache=True, inline="always")
def _highest(buf, m, priority):
    """builtin._highest: max by (priority, arrival, seq), i.e. by (priority, row)."""
    top = buf[0]
    for q in range(1, m):
        r = buf[q]
        if priority[r] > priority[top] or (priority[r] == priority[top] and r > top):
            top = r
    return top


@njit(cache=True, inline="always")
def _mode_of(p, p_max):
    if p == p_max:
        return OVERRIDE
    return FUSED if p > 0.0 else FALLBACK


@njit(cache=True, nogil=True)
def priority_wta(start, rows, behavior, value, priority, include, p_max,
                 raw, mode, n_live, winner, defer):  # fmt: skip
    """builtin.priority_wta."""
    n = start.shape[0] - 1
    buf = np.empty(max(1, int((start[1:] - start[:-1]).max()) if n else 1), dtype=np.int64)
    for i in range(n):
        m = _gather(start, rows, i, behavior, include, buf)
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            mode[i] = IDLE
            raw[i] = 0.0
            continue
        top = _highest(buf, m, priority)
        raw[i] = value[top]
        mode[i] = _mode_of(priority[top], p_max)
        winner[i] = behavior[top]


@njit(cache=True, nogil=True)
def wta_incumbent(start, rows, behavior, value, priority, include, p_max, state,
                  raw, mode, n_live, winner, defer):  # fmt: skip
    """builtin.wta_incumbent; ``state[0]`` is the incumbent's behavior row (-1: none),
    carried from block to block as ``ctx.state`` is from tick to tick."""
    n = start.shape[0] - 1
    buf = np.empty(max(1, int((start[1:] - start[:-1]).max()) if n else 1), dtype=np.int64)
    inc = state[0]
    for i in range(n):
        m = _gather(start, rows, i, behavior, include, buf)
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            inc = -1
            mode[i] = IDLE
            raw[i] = 0.0
            continue
        held = -1
        for q in range(m):
            r = buf[q]
            if behavior[r] == inc and r > held:
                held = r
        if held >= 0:
            ok = True
            for q in range(m):
                if priority[buf[q]] > priority[held]:
                    ok = False
            if ok:
                raw[i] = value[held]
                mode[i] = _mode_of(priority[held], p_max)
                winner[i] = behavior[held]
                continue
        top = _highest(buf, m, priority)
        inc = behavior[top]
        raw[i] = value[top]
        mode[i] = _mode_of(priority[top], p_max)
        winner[i] = behavior[top]
    state[0] = inc


@njit(cache=True, inline="always")
def _stable_order(xs, c, order):
    """Indices 0..c-1 sorted by ``xs`` stably with ``<`` only, as Python's ``sorted``."""
    for q in range(c):
        order[q] = q
    for q in range(1, c):
        k = order[q]
        x = xs[k]
        p = q - 1
        while p >= 0 and x < xs[order[p]]:
            order[p + 1] = order[p]
            p -= 1
        order[p + 1] = k


@njit(cache=True, nogil=True)
def weighted_median(start, rows, behavior, value, priority, include, p_max,
                    raw, mode, n_live, winner, defer):  # fmt: skip
    """builtin.weighted_median (``_median_picks``' value)."""
    n = start.shape[0] - 1
    size = max(1, int((start[1:] - start[:-1]).max()) if n else 1)
    buf = np.empty(size, dtype=np.int64)
    cb = np.empty(size, dtype=np.int64)
    xs = np.empty(size)
    ws = np.empty(size)
    order = np.empty(size, dtype=np.int64)
    for i in range(n):
        m = _gather(start, rows, i, behavior, include, buf)
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            mode[i] = IDLE
            raw[i] = 0.0
            continue
        top = _top(buf, m, priority, p_max)
        if top >= 0:
            raw[i] = value[top]
            mode[i] = OVERRIDE
            winner[i] = behavior[top]
            continue
        c, pos = _counted(buf, m, priority, cb)
        any_w = False
        for q in range(c):
            xs[q] = value[cb[q]]
            ws[q] = priority[cb[q]]
            if ws[q] > 0.0:
                any_w = True
        if not any_w:
            for q in range(c):
                ws[q] = 1.0
        _stable_order(xs, c, order)
        total = 0.0
        for q in range(c):
            total += ws[q]
        half = total / 2.0
        acc = 0.0
        lo = xs[order[c - 1]]
        for q in range(c):
            acc += ws[order[q]]
            if acc >= half:
                lo = xs[order[q]]
                break
        acc = 0.0
        hi = xs[order[0]]
        for q in range(c - 1, -1, -1):
            acc += ws[order[q]]
            if acc >= half:
                hi = xs[order[q]]
                break
        y = lo if lo == hi else (lo + hi) / 2.0
        raw[i] = y
        mode[i] = FUSED if pos else FALLBACK
        defer[i] = not _finite(y)


@njit(cache=True, inline="always")
def _key_gt(a0, a1, a2, b0, b1, b2):
    """Python's ``(a0, a1, a2) > (b0, b1, b2)`` for floats: the first unequal pair decides."""
    if a0 != b0:
        return a0 > b0
    if a1 != b1:
        return a1 > b1
    if a2 != b2:
        return a2 > b2
    return False


@njit(cache=True, nogil=True)
def damn(start, rows, behavior, value, priority, include, p_max, lo, hi,
         step0, sigma, max_cands, raw, mode, n_live, winner, defer):  # fmt: skip
    """builtin damn (``_damn_pick``' candidate): the grid ``k * step`` within 4 sigma of the
    (bounded) votes and the range, plus the votes' values, deduplicated as a Python set
    keeps the first of equal floats, in ascending order; the best Gaussian total wins, ties
    to the candidate nearer the weighted mean, then nearer 0."""
    n = start.shape[0] - 1
    size = max(1, int((start[1:] - start[:-1]).max()) if n else 1)
    buf = np.empty(size, dtype=np.int64)
    cb = np.empty(size, dtype=np.int64)
    xs = np.empty(size)
    ws = np.empty(size)
    extra = np.empty(size)
    inv2s2 = 1.0 / (2.0 * sigma * sigma)
    tab, inv_h = _kernel_table(sigma, inv2s2)
    for i in range(n):
        m = _gather(start, rows, i, behavior, include, buf)
        n_live[i] = m
        winner[i] = -1
        defer[i] = False
        if m == 0:
            mode[i] = IDLE
            raw[i] = 0.0
            continue
        top = _top(buf, m, priority, p_max)
        if top >= 0:
            raw[i] = value[top]
            mode[i] = OVERRIDE
            winner[i] = behavior[top]
            continue
        c, pos = _counted(buf, m, priority, cb)
        mode[i] = FUSED if pos else FALLBACK
        for q in range(c):
            r = cb[q]
            xs[q] = clamp(value[r], lo, hi)
            ws[q] = priority[r] if priority[r] > 0.0 else 1.0
        mn = xs[0]
        mx = xs[0]
        for q in range(1, c):
            if xs[q] < mn:
                mn = xs[q]
            if xs[q] > mx:
                mx = xs[q]
        a = mn - 4.0 * sigma
        if lo > a:
            a = lo
        b = mx + 4.0 * sigma
        if hi < b:
            b = hi
        step = step0
        qa = a / step
        qb = b / step
        if not (abs(qa) < EXACT and abs(qb) < EXACT):
            defer[i] = True
            raw[i] = 0.0
            continue
        k0 = math.ceil(qa)
        k1 = math.floor(qb)
        if k1 - k0 + 1 > max_cands:
            scale = math.ceil(float(k1 - k0 + 1) / float(max_cands))
            step = step * float(scale)
            k0 = math.ceil(a / step)
            k1 = math.floor(b / step)
        if k1 - k0 + 1 > 2 * max_cands + 2:  # (cannot happen after the widening; be safe)
            defer[i] = True
            raw[i] = 0.0
            continue
        # each vote's value as the candidate set holds it: a set keeps the first of equal
        # floats (the grid's ``k * step``, k0 <= k <= k1, then the votes' in order)
        for q in range(c):
            x = xs[q]
            extra[q] = x
            kk = math.floor(x / step)
            for k in range(kk - 1, kk + 2):
                if k0 <= k <= k1 and float(k) * step == x:
                    extra[q] = float(k) * step
            for p in range(q):
                if extra[p] == x:
                    extra[q] = extra[p]
        total_w = 0.0
        mean = 0.0
        for q in range(c):
            total_w += ws[q]
            mean += ws[q] * xs[q]
        mean /= total_w
        if not _finite(mean):  # NaN keys order differently: leave it to Python
            defer[i] = True
            raw[i] = 0.0
            continue
        raw[i] = _damn_best(k0, k1, step, extra, c, xs, ws, c, inv2s2, mean, tab, inv_h)
        defer[i] = not _finite(raw[i])


@njit(cache=True, inline="always")
def _score(cc, xs, ws, c, inv2s2):
    """A candidate's total, as ``_damn_pick`` adds it."""
    score = 0.0
    for q in range(c):
        d = cc - xs[q]
        score += ws[q] * math.exp(-d * d * inv2s2)
    return score


TABLE_PER_SIGMA = 64  # entries of the kernel table per sigma of distance
TABLE_SIGMAS = 40  # beyond 40 sigma the kernel is exp(-800): 0.0 in doubles


@njit(cache=True, nogil=True)
def _kernel_table(sigma, inv2s2):
    """The kernel ``exp(-d^2 / 2 sigma^2)`` at the distances ``j * h`` (``h = sigma /
    TABLE_PER_SIGMA``), and ``1 / h``: ``tab[int(d / h)]`` bounds the kernel at any distance
    ``d >= 0`` from above (the kernel decreases with the distance), without an ``exp``."""
    h = sigma / TABLE_PER_SIGMA
    n = TABLE_PER_SIGMA * TABLE_SIGMAS + 2
    tab = np.empty(n)
    for j in range(n):
        d = j * h
        tab[j] = math.exp(-d * d * inv2s2)
    return tab, 1.0 / h


@njit(cache=True, inline="always")
def _bound_score(c_lo, c_hi, xs, ws, c, tab, inv_h):
    """An upper bound of the total of every candidate in ``[c_lo, c_hi]``: each vote's
    kernel at its distance to the interval (0 inside), read from the table at the distance
    rounded down (a larger value: the kernel decreases)."""
    last = float(tab.shape[0] - 1)
    ub = 0.0
    for q in range(c):
        x = xs[q]
        # (selects, not branches: which side of the interval a vote is on is unpredictable)
        d = max(max(c_lo - x, x - c_hi), 0.0)
        ub += ws[q] * tab[int(min(d * inv_h, last))]
    return ub


@njit(cache=True, inline="always")
def _cannot_win(ub, b0):
    """Whether a bound ``ub`` is below the best total ``b0`` by a margin far above the
    rounding of a sum of exps and of the table's bound (both relative, about 1e-15 a
    term), so that no candidate under it can reach ``b0``, let alone tie it. Totals too
    small for the margin to be safe (subnormal) are never pruned."""
    return b0 > 1e-290 and ub * (1.0 + 1e-9) + 1e-300 < b0


@njit(cache=True, inline="always")
def _better(sc, k1_, k2_, cc, b0, b1, b2, best_c):
    """Whether candidate ``cc`` replaces the best: a larger key, or an equal key and a
    smaller candidate (the one Python's ascending scan meets first)."""
    return _key_gt(sc, k1_, k2_, b0, b1, b2) or (
        sc == b0 and k1_ == b1 and k2_ == b2 and cc < best_c
    )


@njit(cache=True, nogil=True)
def _damn_best(k0, k1, step, extra, ne, xs, ws, c, inv2s2, mean, tab, inv_h):
    """``_damn_pick``'s winner among the grid ``k * step`` (k0..k1) and the votes' values
    (``extra``, as the candidate set holds them): the candidate of largest key
    ``(score, -|c - mean|, -|c|)``, the smallest of equal keys, as Python's ascending scan
    with ``>`` keeps it.

    Why not that scan: it computes every candidate's total (hundreds per tick, each a sum of
    exps). Branch and bound gives the same winner in any order: the heaviest vote's own
    candidate is scored first (a high total), then every other candidate or block of
    candidates whose upper bound (``_bound_score``, read from a table of the kernel, no
    exp; with ``_cannot_win``'s margin) is below the best total so far is skipped, since
    none of them can reach it, let alone tie; every other candidate is scored exactly as
    the scan scores it. Blocks of 32 grid candidates, then of 4, then one by one."""
    best_c = 0.0
    b0 = -math.inf
    b1 = 0.0
    b2 = 0.0
    first = 0
    for q in range(1, c):
        if ws[q] > ws[first]:
            first = q
    for p0 in range(ne):
        p = first if p0 == 0 else (p0 - 1 if p0 <= first else p0)
        cc = extra[p]
        if p0 > 0 and _cannot_win(_bound_score(cc, cc, xs, ws, c, tab, inv_h), b0):
            continue
        sc = _score(cc, xs, ws, c, inv2s2)
        k1_ = -abs(cc - mean)
        k2_ = -abs(cc)
        if _better(sc, k1_, k2_, cc, b0, b1, b2, best_c):
            best_c, b0, b1, b2 = cc, sc, k1_, k2_
    big = 32
    small = 4
    for s0 in range(k0, k1 + 1, big):
        s1 = min(k1 + 1, s0 + big)
        if _cannot_win(_bound_score(float(s0) * step, float(s1 - 1) * step, xs, ws, c, tab,
                                    inv_h), b0):  # fmt: skip
            continue
        for t0 in range(s0, s1, small):
            t1 = min(s1, t0 + small)
            if _cannot_win(_bound_score(float(t0) * step, float(t1 - 1) * step, xs, ws, c,
                                        tab, inv_h), b0):  # fmt: skip
                continue
            for k in range(t0, t1):
                cc = float(k) * step
                if _cannot_win(_bound_score(cc, cc, xs, ws, c, tab, inv_h), b0):
                    continue
                sc = _score(cc, xs, ws, c, inv2s2)
                k1_ = -abs(cc - mean)
                k2_ = -abs(cc)
                if _better(sc, k1_, k2_, cc, b0, b1, b2, best_c):
                    best_c, b0, b1, b2 = cc, sc, k1_, k2_
    if b0 == -math.inf:  # no candidate at all cannot happen (the votes are candidates)
        return math.nan
    return best_c


# --------------------------------------------------------------------------- attribution


@njit(cache=True, nogil=True)
def equation1_shares(start, rows, behavior, priority, p_max, live, count, weight, over, supp):
    """Equation 1's attribution over a live table (``attribution.PRIORITY``, every live
    vote counted): per behavior row and tick, whether it had a live vote, how many, its
    share (the override winner 1; else its positive priorities over their total; else its
    votes over the live votes), whether it held the override, whether its zero-priority
    vote was ignored beside a positive one. The outputs are (ticks x behaviors), zeroed
    (a tick's row is contiguous)."""
    n = start.shape[0] - 1
    nb = live.shape[1]
    psum = np.zeros(max(1, nb))
    cpos = np.zeros(max(1, nb), dtype=np.int64)
    for i in range(n):
        top = -1
        tot = 0
        npos = 0
        for e in range(start[i], start[i + 1]):
            r = rows[e]
            j = behavior[r]
            live[i, j] = True
            count[i, j] += 1
            tot += 1
            p = priority[r]
            if p > 0.0:
                cpos[j] += 1
                psum[j] += p
                npos += 1
            if p == p_max and r > top:
                top = r
        if tot == 0:
            continue
        den = 0.0
        for j in range(nb):
            den += psum[j]
        for j in range(nb):
            if not live[i, j]:
                continue
            if npos > 0:
                weight[i, j] = psum[j] / den if cpos[j] > 0 else 0.0
                supp[i, j] = count[i, j] > cpos[j]
            else:
                weight[i, j] = count[i, j] / tot
            psum[j] = 0.0
            cpos[j] = 0
        if top >= 0:
            for j in range(nb):
                weight[i, j] = 0.0
            over[i, behavior[top]] = True
            weight[i, behavior[top]] = 1.0
