"""The built-in fusion policies (see ``docs/policies.md``); importing this module registers
them. Every policy sums over the live votes in the order ``LiveSet.live`` gives (behavior,
arrival, seq), so each one is deterministic to the bit. Policies that keep the seed's special
cases share :func:`special_cases`: the latest ``p_max`` vote overrides
(:func:`~bbs_replay.fusion.top_vote`), and zero-priority votes count only when nothing else is
live. Each declares its attribution (``attribution.py``) and, where it has one, its batch
form (``batch.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from ..fusion import FuseContext, Fusion, bound, plain_mean, top_vote
from ..records import Mode
from ..vote import Vote
from .attribution import (
    EQUAL,
    LINEAR_DECAY,
    NOMINAL_PRIORITY,
    PRIORITY,
    RATE_NORMALIZED,
    WINNER,
)
from .batch import weighted_block
from .registry import policy


def special_cases(
    live: Sequence[Vote], ctx: FuseContext, combine: Callable[[Sequence[Vote]], float]
) -> Fusion:
    """The seed's override and zero-priority rules around a way of combining.

    ``combine`` gets the positive-priority votes (mode ``FUSED``), or, when only
    zero-priority votes are live, all of them with the priorities they have (mode
    ``FALLBACK``; combine functions treat a zero-priority set as equally weighted).
    """
    top = top_vote(live, ctx.p_max)
    if top is not None:
        return Fusion(top.value, Mode.OVERRIDE, top.behavior)
    counted = [v for v in live if v.priority > 0.0]
    if counted:
        return Fusion(combine(counted), Mode.FUSED)
    if live:
        return Fusion(combine(live), Mode.FALLBACK)
    return Fusion(None, Mode.IDLE)


def mode_of(priority: float, p_max: float) -> Mode:
    """The mode of a winner-takes-all pick of a vote with ``priority``."""
    if priority == p_max:
        return Mode.OVERRIDE
    return Mode.FUSED if priority > 0.0 else Mode.FALLBACK


def bounded(x: float, votes: Sequence[Vote]) -> float:
    """``x`` bounded to the range of the votes' values."""
    lo = min(v.value for v in votes)
    hi = max(v.value for v in votes)
    return bound(x, lo, hi)


def weighted_mean(votes: Sequence[Vote], weights: Sequence[float]) -> float:
    """``sum(w*x) / sum(w)`` in the given order, bounded to the values' range; the plain
    mean when every weight is zero."""
    num = 0.0
    den = 0.0
    for v, w in zip(votes, weights, strict=True):
        num += w * v.value
        den += w
    if den > 0.0:
        return bounded(num / den, votes)
    return plain_mean(votes)


# --------------------------------------------------------------------------- the seed's rule


@policy(
    "weighted",
    "the seed's rule: priority-weighted mean, 0-priority only alone, p_max wins",
    attribution=PRIORITY,
    batch=weighted_block,
)
def weighted(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Equation 1 of the seed with its two special cases (design §2).

    1. Some live vote has ``priority == p_max``: the latest-arriving one (largest
       ``(arrival, seq)``) alone decides; mode ``OVERRIDE``.
    2. Else the votes with ``priority > 0``: ``sum(p*x) / sum(p)`` in summation order, then
       bounded to the range of those votes' values (so rounding can never leave it); ``FUSED``.
    3. Else (all live votes have priority 0): their plain mean; ``FALLBACK``.
    4. Else ``IDLE``.
    """
    top = top_vote(live, ctx.p_max)
    if top is not None:
        return Fusion(top.value, Mode.OVERRIDE, top.behavior)
    num = 0.0
    den = 0.0
    lo = math.inf
    hi = -math.inf
    for v in live:
        p = v.priority
        if p > 0.0:
            x = v.value
            num += p * x
            den += p
            if x < lo:
                lo = x
            if x > hi:
                hi = x
    if den > 0.0:
        return Fusion(bound(num / den, lo, hi), Mode.FUSED)
    if live:
        return Fusion(plain_mean(live), Mode.FALLBACK)
    return Fusion(None, Mode.IDLE)


# --------------------------------------------------------------------------- lifetimes / slots


@policy(
    "weighted_accumulate",
    "weighted, no supersede: every live vote counts (fast behaviors over-count)",
    supersede=False,
    attribution=PRIORITY,
)
def weighted_accumulate(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Equation 1 with lifetimes but without supersede: every live vote counts, several per
    behavior, so a behavior voting ten times as often weighs about ten times as much. The
    seed's first problem, made visible (compare with ``weighted``)."""
    return weighted(live, ctx)


@policy(
    "consume_once",
    "no lifetimes: each vote counts at the next tick only (the prior work)",
    live_rule="consume_once",
    supersede=False,
    attribution=PRIORITY,
)
def consume_once(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Equation 1 over the votes that arrived since the previous tick, each used once and
    then dropped, as in the prior work [1] the seed criticizes: fast behaviors vote more
    often and so weigh more, and a behavior slower than the effector is present only at the
    ticks right after its votes (``IDLE`` in between, where the idle rule holds or zeroes)."""
    return weighted(live, ctx)


@policy(
    "rate_normalized",
    "every live vote counts, priority divided by its behavior's live-vote count",
    supersede=False,
    attribution=RATE_NORMALIZED,
)
def rate_normalized(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Lifetimes without supersede, but each vote's priority divided by the number of live
    votes of its behavior, so every behavior weighs its (mean) priority whatever its vote
    rate: another fix for the fast-behavior bias, keeping every vote's value."""
    counts: dict[str, int] = {}
    for v in live:
        counts[v.behavior] = counts.get(v.behavior, 0) + 1

    def combine(votes: Sequence[Vote]) -> float:
        return weighted_mean(votes, [v.priority / counts[v.behavior] for v in votes])

    return special_cases(live, ctx, combine)


# --------------------------------------------------------------------------- other arbiters


@policy(
    "plain_mean", "the unweighted mean of every live vote, priorities ignored", attribution=EQUAL
)
def plain_mean_policy(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """The mean of all live values; priorities, and so overrides and the zero-priority rule,
    play no part. A baseline that shows what priorities buy."""
    if not live:
        return Fusion(None, Mode.IDLE)
    return Fusion(plain_mean(live), Mode.FUSED)


def _highest(live: Sequence[Vote]) -> Vote:
    """The live vote of highest priority, ties to the latest arrival."""
    return max(live, key=lambda v: (v.priority, v.arrival_ns, v.seq))


@policy(
    "priority_wta",
    "winner takes all: the highest-priority live vote alone (twist_mux style)",
    attribution=WINNER,
)
def priority_wta(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """The live vote of highest priority decides alone; ties go to the latest arrival
    (largest ``(arrival, seq)``), as a multiplexer such as ROS twist_mux picks its input.
    Mode ``OVERRIDE`` when the winner has ``p_max``, ``FALLBACK`` when it has priority 0,
    else ``FUSED``; the winner is always named."""
    if not live:
        return Fusion(None, Mode.IDLE)
    top = _highest(live)
    return Fusion(top.value, mode_of(top.priority, ctx.p_max), top.behavior)


@policy(
    "wta_incumbent",
    "winner takes all with hysteresis: the winner holds until it expires",
    attribution=WINNER,
)
def wta_incumbent(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Like ``priority_wta``, but the current winner keeps control while it has a live vote
    and no live vote has a strictly higher priority than that vote; then the highest
    (latest on ties) takes over. Remembers the incumbent in ``ctx.state``; avoids the
    chatter of a plain winner-takes-all between behaviors of equal priority."""
    if not live:
        ctx.state.pop("incumbent", None)
        return Fusion(None, Mode.IDLE)
    incumbent = ctx.state.get("incumbent")
    mine = [v for v in live if v.behavior == incumbent]
    if mine:
        held = max(mine, key=lambda v: (v.arrival_ns, v.seq))
        if all(v.priority <= held.priority for v in live):
            return Fusion(held.value, mode_of(held.priority, ctx.p_max), held.behavior)
    top = _highest(live)
    ctx.state["incumbent"] = top.behavior
    return Fusion(top.value, mode_of(top.priority, ctx.p_max), top.behavior)


@policy(
    "weighted_median",
    "the priority-weighted median, with the seed's special cases",
    attribution=NOMINAL_PRIORITY,
)
def weighted_median(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """The seed's special cases, but the positive-priority votes combine by their weighted
    median: sorted by value (then behavior, arrival, seq), the first value at which the
    cumulative priority reaches half the total. Robust to one extreme vote; the fallback is
    the plain (lower) median of the zero-priority votes."""

    def combine(votes: Sequence[Vote]) -> float:
        ordered = sorted(votes, key=lambda v: v.value)  # stable: ties keep summation order
        weights = [v.priority for v in ordered]
        total = 0.0
        for w in weights:
            total += w
        if total <= 0.0:
            weights = [1.0] * len(ordered)
            total = float(len(ordered))
        acc = 0.0
        for v, w in zip(ordered, weights, strict=True):
            acc += w
            if acc >= total / 2.0:
                return v.value
        return ordered[-1].value

    return special_cases(live, ctx, combine)


@policy(
    "decay",
    "weighted, each vote's weight falling linearly to zero over its lifetime",
    attribution=LINEAR_DECAY,
)
def decay(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """The seed's special cases, with each positive vote weighted ``p * (1 - age/lifetime)``
    (``age = t - arrival``): fresh votes count fully, old ones fade instead of dropping out
    at once. The fallback is the plain mean."""
    t = ctx.t_ns

    def combine(votes: Sequence[Vote]) -> float:
        weights = [v.priority * (1.0 - (t - v.arrival_ns) / v.lifetime_ns) for v in votes]
        return weighted_mean(votes, weights)

    return special_cases(live, ctx, combine)


DAMN_CANDIDATES = 101
DAMN_WIDTH = 0.1  # kernel sigma as a fraction of the candidates' span


@policy(
    "damn",
    "command voting (DAMN): priority-weighted kernels over candidates, the argmax",
    attribution=NOMINAL_PRIORITY,
)
def damn(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Command arbitration by voting, after Rosenblatt's DAMN: each counted vote spreads
    its priority over candidate values with a Gaussian kernel around its value; the
    candidate with the highest total wins (the first on ties). Candidates: 101 evenly
    spaced over the effector's range when it is finite, else over the votes' range; the
    kernel's sigma is a tenth of that span. Unlike a mean, two opposed votes (pass left,
    pass right) give one of them, not the average between them. Keeps the seed's special
    cases; zero-priority votes weigh 1 in the fallback."""

    def combine(votes: Sequence[Vote]) -> float:
        xs = [v.value for v in votes]
        ws = [v.priority if v.priority > 0.0 else 1.0 for v in votes]
        if math.isfinite(ctx.lo) and math.isfinite(ctx.hi) and ctx.hi > ctx.lo:
            lo, hi = ctx.lo, ctx.hi
        else:
            lo, hi = min(xs), max(xs)
        if hi <= lo:
            return lo
        span = hi - lo
        inv2s2 = 1.0 / (2.0 * (DAMN_WIDTH * span) ** 2)
        best_c, best_score = lo, -math.inf
        for k in range(DAMN_CANDIDATES):
            c = lo + span * k / (DAMN_CANDIDATES - 1)
            score = 0.0
            for x, w in zip(xs, ws, strict=True):
                d = c - x
                score += w * math.exp(-d * d * inv2s2)
            if score > best_score:
                best_c, best_score = c, score
        return best_c

    return special_cases(live, ctx, combine)
