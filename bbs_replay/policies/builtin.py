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
from collections.abc import Callable, Mapping, Sequence

from ..fusion import FuseContext, Fusion, bound, plain_mean, top_vote
from ..records import Mode
from ..vote import Vote
from . import twist_mux as twist_mux  # registers ``twist_mux`` (its own module: locks, params)
from .attribution import EQUAL, PRIORITY, WINNER, Attribution, winner_first
from .base import Param, Policy
from .batch import (
    damn_batch,
    decay_batch,
    plain_mean_batch,
    priority_wta_batch,
    rate_normalized_batch,
    weighted_batch,
    weighted_median_batch,
    weighted_walk,
    wta_incumbent_batch,
)
from .registry import policy, register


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
    batch=weighted_batch,
    walk=weighted_walk,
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
    batch=weighted_batch,
    walk=weighted_walk,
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
    batch=weighted_batch,
    walk=weighted_walk,
)
def consume_once(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Equation 1 over the votes that arrived since the previous tick, each used once and
    then dropped, as in the prior work [1] the seed criticizes: fast behaviors vote more
    often and so weigh more, and a behavior slower than the effector is present only at the
    ticks right after its votes (``IDLE`` in between, where the idle rule holds or zeroes)."""
    return weighted(live, ctx)


def _counted(live: Sequence[Vote]) -> list[Vote]:
    """The votes Equation 1 combines: the positive-priority ones, or all when none is."""
    pos = [v for v in live if v.priority > 0.0]
    return pos if pos else list(live)


def _per_behavior(votes: Sequence[Vote]) -> list[float]:
    """``1 / (votes of the same behavior)`` per vote: each behavior weighs 1 in total."""
    counts: dict[str, int] = {}
    for v in votes:
        counts[v.behavior] = counts.get(v.behavior, 0) + 1
    return [1.0 / counts[v.behavior] for v in votes]


def _rate_weights(votes: Sequence[Vote]) -> list[float]:
    """rate_normalized's weight of each counted vote: its priority over its behavior's count
    among the counted votes; in the fallback (all priority 0) ``1 / count``."""
    share = _per_behavior(votes)
    if any(v.priority > 0.0 for v in votes):
        return [v.priority * s for v, s in zip(votes, share, strict=True)]
    return share


def on_counted(
    live: Sequence[Vote], weigh: Callable[[list[Vote]], Sequence[float]]
) -> list[float]:
    """Per live vote, the weight ``weigh`` gives it among the counted votes (0 for a vote
    Equation 1 does not count); the attribution functions below share it."""
    counted = _counted(live)
    w = dict(zip(map(id, counted), weigh(counted), strict=True))
    return [w.get(id(v), 0.0) for v in live]


def _rate_attribution(live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> list[float]:
    return on_counted(live, _rate_weights)


@policy(
    "rate_normalized",
    "every live vote counts; a behavior's priority is shared among its votes",
    supersede=False,
    attribution=Attribution(
        "rate-normalized priority",
        "the override winner, else each counted vote's priority over its behavior's counted "
        "votes, normalized",
        winner_first(_rate_attribution),
    ),
    batch=rate_normalized_batch,
)
def rate_normalized(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Lifetimes without supersede, but every behavior weighs its mean priority whatever its
    vote rate: among the votes Equation 1 counts (the positive-priority ones; all of them in
    the fallback), each vote's priority is divided by the number of counted votes of its
    behavior. In the fallback (only zero-priority votes live) each behavior weighs 1, shared
    among its votes, so the bias stays out there too. Keeps the seed's override."""
    return special_cases(live, ctx, lambda votes: weighted_mean(votes, _rate_weights(votes)))


# --------------------------------------------------------------------------- other arbiters


@policy(
    "plain_mean",
    "the unweighted mean of every live vote, priorities ignored",
    attribution=EQUAL,
    batch=plain_mean_batch,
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
    "winner takes all: the highest-priority live vote alone, the latest on ties",
    attribution=WINNER,
    batch=priority_wta_batch,
)
def priority_wta(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """The live vote of highest priority decides alone; ties go to the latest arrival
    (largest ``(arrival, seq)``). (ROS twist_mux, which this resembles, breaks ties by the
    order of its configuration instead.) Mode ``OVERRIDE`` when the winner has ``p_max``,
    ``FALLBACK`` when it has priority 0,
    else ``FUSED``; the winner is always named."""
    if not live:
        return Fusion(None, Mode.IDLE)
    top = _highest(live)
    return Fusion(top.value, mode_of(top.priority, ctx.p_max), top.behavior)


@policy(
    "wta_incumbent",
    "winner takes all with hysteresis: the winner holds until it expires",
    attribution=WINNER,
    batch=wta_incumbent_batch,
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


def _median_picks(votes: Sequence[Vote]) -> tuple[float, list[tuple[Vote, float]]]:
    """The symmetric weighted median of the votes and who produced it.

    Weights are the priorities (all 1 when none is positive). The lower median ``L`` is the
    first value, in ascending order, at which the cumulative weight reaches half the total;
    the upper median ``U`` the first, in descending order, at which it does. The median is
    ``L`` when ``L == U``, else ``(L + U) / 2``, so negating every vote negates the median
    exactly. The picks: the votes at ``L`` and at ``U`` (half each when they differ), each
    side shared by priority."""
    weights = [v.priority for v in votes]
    if not any(w > 0.0 for w in weights):
        weights = [1.0] * len(votes)
    order = sorted(range(len(votes)), key=lambda k: votes[k].value)  # stable
    total = 0.0
    for w in weights:
        total += w
    half = total / 2.0

    def first(indices: list[int]) -> float:
        acc = 0.0
        for k in indices:
            acc += weights[k]
            if acc >= half:
                return votes[k].value
        return votes[indices[-1]].value

    lo, hi = first(order), first(order[::-1])
    value = lo if lo == hi else (lo + hi) / 2.0
    picks: list[tuple[Vote, float]] = []
    for side, part in ((lo, 0.5), (hi, 0.5)) if lo != hi else ((lo, 1.0),):
        at = [k for k in range(len(votes)) if votes[k].value == side]
        wsum = math.fsum(weights[k] for k in at)
        picks += [(votes[k], part * weights[k] / wsum if wsum > 0 else part / len(at))
                  for k in at]  # fmt: skip
    return value, picks


def _median_attribution(live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> list[float]:
    def weigh(votes: list[Vote]) -> list[float]:
        share = {id(v): w for v, w in _median_picks(votes)[1]}
        return [share.get(id(v), 0.0) for v in votes]

    return on_counted(live, weigh)


@policy(
    "weighted_median",
    "the priority-weighted median (symmetric), with the seed's special cases",
    attribution=Attribution(
        "median pick",
        "the override winner, else the vote(s) at the weighted median (half each to the two "
        "middle votes when it falls between them)",
        winner_first(_median_attribution),
    ),
    batch=weighted_median_batch,
)
def weighted_median(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """The seed's special cases, but the counted votes combine by their symmetric
    priority-weighted median (:func:`_median_picks`): robust to one extreme vote, and
    mirror-symmetric (the median of (0, 10) is 5, of (0, -10) is -5). The fallback is the
    same median of the zero-priority votes with equal weights."""
    return special_cases(live, ctx, lambda votes: _median_picks(votes)[0])


DECAY_TAU_NS = 250_000_000


def _decay_weights(votes: Sequence[Vote], t_ns: int, tau_ns: int) -> list[float]:
    return [v.priority * math.exp(-(t_ns - v.arrival_ns) / tau_ns) for v in votes]


def make_decay(settings: Mapping[str, float | int]) -> Policy:
    """``decay`` with the time constant ``tau`` (ns)."""
    tau = int(settings["tau"])

    def decay(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
        """The seed's special cases, with each counted vote weighted
        ``p * exp(-age / tau)`` (``age = t - arrival``, ``tau`` 0.25 s unless given as
        ``decay:tau=...``): fresh votes count fully, older ones fade exponentially while
        they are live instead of counting fully until they drop out. The fallback is the
        plain mean."""
        t = ctx.t_ns
        # (in the fallback every weight is 0, and weighted_mean gives the plain mean)
        return special_cases(
            live, ctx, lambda votes: weighted_mean(votes, _decay_weights(votes, t, tau))
        )

    def weights(live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> list[float]:
        def weigh(votes: list[Vote]) -> list[float]:
            w = _decay_weights(votes, ctx.t_ns, tau)
            # the fallback (all weights 0): the plain mean's equal weights
            return w if any(x > 0.0 for x in w) else [1.0] * len(votes)

        return on_counted(live, weigh)

    return Policy(
        "decay", decay, "weighted, each vote's weight decaying exponentially with its age",
        attribution=Attribution(
            "decayed priority",
            "the override winner, else each counted vote's p * exp(-age/tau), normalized",
            winner_first(weights),
        ),
        batch=decay_batch(tau),
        params=(Param("tau", "duration", DECAY_TAU_NS, "the time constant of the decay"),),
        configure=make_decay,
    )  # fmt: skip


register(make_decay({"tau": DECAY_TAU_NS}))


DAMN_STEP = 0.01  # candidate spacing, in the effector's units
DAMN_SIGMA = 0.1  # the kernel's standard deviation, in the effector's units
DAMN_MAX_CANDIDATES = 20_001


def _damn_pick(
    votes: Sequence[Vote], lo: float, hi: float, step: float, sigma: float
) -> tuple[float, list[float]]:
    """The winning candidate and each vote's kernel support for it (``w * K(c - x)``)."""
    xs = [bound(v.value, lo, hi) for v in votes]  # beyond the range: a vote for its edge
    ws = [v.priority if v.priority > 0.0 else 1.0 for v in votes]
    a = max(min(xs) - 4.0 * sigma, lo)
    b = min(max(xs) + 4.0 * sigma, hi)
    k0, k1 = math.ceil(a / step), math.floor(b / step)
    if k1 - k0 + 1 > DAMN_MAX_CANDIDATES:  # keep the work bounded: widen the grid
        scale = math.ceil((k1 - k0 + 1) / DAMN_MAX_CANDIDATES)
        step *= scale
        k0, k1 = math.ceil(a / step), math.floor(b / step)
    # the grid, and the votes' own (bounded) values: a sum of kernels peaks between its
    # centers, so the pick never leaves the votes' range and a lone vote gives its value
    cands = sorted({*(k * step for k in range(k0, k1 + 1)), *xs})
    inv2s2 = 1.0 / (2.0 * sigma * sigma)
    total_w = 0.0
    mean = 0.0
    for x, w in zip(xs, ws, strict=True):
        total_w += w
        mean += w * x
    mean /= total_w
    best_c, best_key = cands[0], (-math.inf, 0.0, 0.0)
    for c in cands:
        score = 0.0
        for x, w in zip(xs, ws, strict=True):
            d = c - x
            score += w * math.exp(-d * d * inv2s2)
        # ties: the candidate nearer the weighted mean, then the one nearer zero
        key = (score, -abs(c - mean), -abs(c))
        if key > best_key:
            best_c, best_key = c, key
    support = [w * math.exp(-((best_c - x) ** 2) * inv2s2) for x, w in zip(xs, ws, strict=True)]
    return best_c, support


def make_damn(settings: Mapping[str, float | int]) -> Policy:
    """``damn`` with candidate spacing ``step`` and kernel width ``sigma``."""
    step, sigma = float(settings["step"]), float(settings["sigma"])

    def damn(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
        """Command arbitration by voting, after Rosenblatt's DAMN arbiter: the commands are
        candidates spaced ``step`` apart on a grid anchored at 0 (within the effector's
        range, and within 4 sigma of the votes), and the votes' own values; each counted
        vote spreads its priority over them with a Gaussian kernel of standard deviation
        ``sigma`` around its value (a value beyond the range votes for the range's edge);
        the candidate with the highest total wins. ``step`` (0.01) and ``sigma`` (0.1) are
        in the effector's units, whatever its range (``damn:step=0.05,sigma=0.2``). Ties go
        to the candidate nearer the votes' weighted mean, then to the one nearer zero.
        Unlike a mean, two opposed votes (pass left, pass right) give one of them. Keeps the
        seed's special cases; zero-priority votes weigh 1 in the fallback."""
        return special_cases(
            live, ctx, lambda votes: _damn_pick(votes, ctx.lo, ctx.hi, step, sigma)[0]
        )

    def weights(live: Sequence[Vote], ctx: FuseContext, fusion: Fusion) -> list[float]:
        return on_counted(live, lambda votes: _damn_pick(votes, ctx.lo, ctx.hi, step, sigma)[1])

    return Policy(
        "damn", damn, "command voting (DAMN): Gaussian kernels over candidate commands, the best",
        attribution=Attribution(
            "candidate support",
            "the override winner, else each counted vote's kernel support for the winning "
            "candidate, normalized",
            winner_first(weights),
        ),
        batch=damn_batch(step, sigma, DAMN_MAX_CANDIDATES),
        params=(
            Param("step", "float", DAMN_STEP, "candidate spacing (effector units)"),
            Param("sigma", "float", DAMN_SIGMA, "kernel standard deviation (effector units)"),
        ),
        configure=make_damn,
    )  # fmt: skip


register(make_damn({"step": DAMN_STEP, "sigma": DAMN_SIGMA}))
