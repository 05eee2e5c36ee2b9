"""Per-tick influence matrices: for one effector under one policy, which behaviors were live at
each tick, how much of the fused output's weight each one held, who overrode, whose
zero-priority vote was ignored. Everything the report aggregates starts from a
:class:`TickWeights` (``docs/analyzers.md`` has the definitions).

Three ways to compute it, same definitions:

- **slots** (``weighted`` with supersede and lifetimes, the seed's rule): the replayer's
  :class:`~bbs_replay.replay.SlotTable`, vectorized over ticks;
- **intervals** (``weighted_accumulate``, ``consume_once``: Equation 1 without supersede):
  each vote is live over a run of ticks (``[first tick >= arrival, first tick >= expiry)``, or
  just the first tick at or after its arrival under ``consume_once``), so per-behavior counts
  and priority sums come from difference arrays, vectorized;
- **generic** (any other policy): a per-tick loop feeding a :class:`~bbs_replay.fusion.LiveSet`
  with the policy's live rule and supersede, calling the registered policy (slower).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bbs_replay.errors import PolicyError
from bbs_replay.fusion import Policy, get_policy
from bbs_replay.records import Mode
from bbs_replay.replay import (
    Prepared,
    Replayed,
    SlotTable,
    batchable,
    fuse_slots,
    generic_ticks,
)
from bbs_replay.vote import Vote

#: policies whose fusion is Equation 1 itself (over their own live set)
SEED_FAMILY = ("weighted", "weighted_accumulate", "consume_once")


@dataclass
class TickWeights:
    """One effector under one policy, a column per tick and a row per behavior (name order).

    ``weight[j, i]`` is behavior ``j``'s share of the output's weight at tick ``i`` (each
    non-idle column sums to 1, idle columns are 0); ``count`` the number of its votes the
    policy counted there (1 with supersede), ``live`` whether it had one.
    """

    effector: str
    policy: str
    behaviors: list[str]
    ticks: np.ndarray
    live: np.ndarray  # bool (nb, n)
    count: np.ndarray  # int64 (nb, n)
    weight: np.ndarray  # float64 (nb, n)
    override: np.ndarray  # bool (nb, n): held the max-priority override
    suppressed: np.ndarray  # bool (nb, n): live zero-priority vote ignored
    value: np.ndarray | None = None  # the policy's output per tick (None if not computed)
    mode: np.ndarray | None = None  # int8 Mode values
    clamped: np.ndarray | None = None
    path: str = "slots"

    @property
    def n(self) -> int:
        return len(self.ticks)


def resolve(policy: str | Policy) -> Policy:
    return get_policy(policy) if isinstance(policy, str) else policy


def is_seed_family(pol: Policy) -> bool:
    """Whether ``pol`` is one of the built-in policies that fuse by Equation 1."""
    if pol.name not in SEED_FAMILY:
        return False
    try:
        return get_policy(pol.name).fuse is pol.fuse
    except PolicyError:
        return False


def tick_weights(
    prep: Prepared, effector: str, policy: str | Policy, *, outputs: bool = True
) -> TickWeights:
    """The per-tick matrices of ``effector`` under ``policy``. With ``outputs`` the policy's
    outputs are computed too (the replayer's, at the logged ticks)."""
    pol = resolve(policy)
    if batchable(pol, prep.supersede):
        return _slots(prep, effector, pol)
    if is_seed_family(pol) and not pol.uses_supersede(prep.supersede):
        tw = _intervals(prep, effector, pol)
        if outputs:
            from bbs_replay.replay import replay_effector

            rep = replay_effector(prep.arrays, prep.ticks[effector], prep.specs[effector], pol,
                                  p_max=prep.p_max, supersede=prep.supersede,
                                  groups=prep.groups[effector])  # fmt: skip
            tw.value, tw.mode, tw.clamped = rep.value, rep.mode, rep.clamped
        return tw
    return _generic(prep, effector, pol)


_TABLES: dict[str, object] = {}


def slot_table(prep: Prepared, effector: str) -> SlotTable:
    """``prep.slot_table(effector)``, kept for the latest prepared log (several analyses use
    the same table; it depends on the votes, groups and ticks only)."""
    key = (id(prep.arrays), id(prep.groups), id(prep.ticks))
    if _TABLES.get("key") != key:
        _TABLES.clear()
        _TABLES["key"] = key
        _TABLES["refs"] = (prep.arrays, prep.groups, prep.ticks)  # keep the ids alive
    tables = _TABLES.setdefault("tables", {})
    assert isinstance(tables, dict)
    if effector not in tables:
        tables[effector] = prep.slot_table(effector)
    table: SlotTable = tables[effector]
    return table


def behaviors_of(prep: Prepared, effector: str) -> list[str]:
    return [prep.arrays.names[c] for c in prep.groups[effector]]


# --------------------------------------------------------------------------- slots


def _slots(prep: Prepared, effector: str, pol: Policy) -> TickWeights:
    table = slot_table(prep, effector)
    rep = fuse_slots(table, prep.specs[effector], prep.p_max, name=pol.name)
    live, pri = table.live, table.priority
    nb, n = live.shape
    pos = live & (pri > 0.0)
    mode = rep.mode
    weight = np.zeros((nb, n))
    over = np.zeros((nb, n), dtype=bool)
    is_over = mode == int(Mode.OVERRIDE)
    if is_over.any():
        index = {b: j for j, b in enumerate(table.behaviors)}
        cols = np.flatnonzero(is_over)
        rows = np.array([index[rep.winner[i]] for i in cols.tolist()], dtype=np.int64)  # type: ignore[index]
        over[rows, cols] = True
    den = (np.where(pos, pri, 0.0)).sum(axis=0)
    fused = mode == int(Mode.FUSED)
    fallback = mode == int(Mode.FALLBACK)
    n_live = live.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        weight = np.where(fused, np.where(pos, pri, 0.0) / den, weight)
        weight = np.where(fallback, live / np.maximum(n_live, 1), weight)
    weight = np.where(is_over, over.astype(np.float64), weight)
    suppressed = live & (pri == 0.0) & pos.any(axis=0)
    return TickWeights(effector, pol.name, list(table.behaviors), table.ticks, live,
                       live.astype(np.int64), weight, over, suppressed, rep.value, rep.mode,
                       rep.clamped, "slots")  # fmt: skip


# --------------------------------------------------------------------------- intervals


def _intervals(prep: Prepared, effector: str, pol: Policy) -> TickWeights:
    a = prep.arrays
    ticks = prep.ticks[effector]
    groups = prep.groups[effector]
    behaviors = [a.names[c] for c in groups]
    nb, n = len(behaviors), len(ticks)
    v = prep.votes_of(effector)
    code_to_row = {c: j for j, c in enumerate(groups)}
    lut = np.zeros(len(a.names), dtype=np.int64)
    for c, j in code_to_row.items():
        lut[c] = j
    j_of = lut[v.behavior]
    arr = v.arrival_ns
    pri = v.priority
    s = np.searchsorted(ticks, arr, side="left")
    if pol.live_rule == "consume_once":
        f = np.minimum(s + 1, n)
    else:
        f = np.searchsorted(ticks, arr + v.lifetime_ns, side="left")
    ok = f > s
    j_of, s, f, pri = j_of[ok], s[ok], f[ok], pri[ok]

    def run(weights: np.ndarray | None) -> np.ndarray:
        """Per behavior and tick, the sum of ``weights`` (1 if None) over live votes."""
        w = np.ones(len(s)) if weights is None else weights
        diff = np.bincount(j_of * (n + 1) + s, w, minlength=nb * (n + 1))
        diff -= np.bincount(j_of * (n + 1) + f, w, minlength=nb * (n + 1))
        out: np.ndarray = np.cumsum(diff.reshape(nb, n + 1), axis=1)[:, :n]
        return out

    count = np.rint(run(None)).astype(np.int64)
    is_pos = pri > 0.0
    count_pos = np.rint(run(is_pos.astype(np.float64))).astype(np.int64)
    count_zero = count - count_pos
    psum = np.where(count_pos > 0, run(np.where(is_pos, pri, 0.0)), 0.0)
    # the override: the latest-arriving live p_max vote; rows are in (arrival, seq) order, so
    # writing each one's live run in order leaves the latest one where runs overlap
    winner = np.full(n, -1, dtype=np.int64)
    for jj, ss, ff in zip(j_of[pri == prep.p_max].tolist(), s[pri == prep.p_max].tolist(),
                          f[pri == prep.p_max].tolist(), strict=True):  # fmt: skip
        winner[ss:ff] = jj
    is_over = winner >= 0
    den = psum.sum(axis=0)
    total = count.sum(axis=0)
    has_pos = count_pos.sum(axis=0) > 0
    weight = np.zeros((nb, n))
    with np.errstate(invalid="ignore", divide="ignore"):
        weight = np.where(has_pos, psum / den, np.where(total > 0, count / total, 0.0))
    over = np.zeros((nb, n), dtype=bool)
    cols = np.flatnonzero(is_over)
    over[winner[cols], cols] = True
    weight = np.where(is_over, over.astype(np.float64), weight)
    live = count > 0
    suppressed = (count_zero > 0) & has_pos
    return TickWeights(effector, pol.name, behaviors, ticks, live, count, weight, over,
                       suppressed, path="intervals")  # fmt: skip


# --------------------------------------------------------------------------- generic


def _generic(prep: Prepared, effector: str, pol: Policy) -> TickWeights:
    a = prep.arrays
    ticks = prep.ticks[effector]
    groups = prep.groups[effector]
    behaviors = [a.names[c] for c in groups]
    index = {b: j for j, b in enumerate(behaviors)}
    votes = prep.votes_of(effector).to_votes()
    spec = prep.specs[effector]
    nb, n = len(behaviors), len(ticks)
    live_m = np.zeros((nb, n), dtype=bool)
    count = np.zeros((nb, n), dtype=np.int64)
    weight = np.zeros((nb, n))
    over = np.zeros((nb, n), dtype=bool)
    supp = np.zeros((nb, n), dtype=bool)
    value = np.empty(n)
    mode = np.empty(n, dtype=np.int8)
    clamped = np.empty(n, dtype=bool)
    for tk in generic_ticks(votes, ticks, spec, pol, p_max=prep.p_max,
                            supersede=pol.uses_supersede(prep.supersede)):  # fmt: skip
        i, t, live, m, w = tk.index, tk.t_ns, tk.live, tk.mode, tk.winner
        value[i], mode[i], clamped[i] = tk.value, int(m), tk.clamped
        any_pos = False
        for vote in live:
            j = index[vote.behavior]
            live_m[j, i] = True
            count[j, i] += 1
            any_pos = any_pos or vote.priority > 0.0
        if any_pos:
            for vote in live:
                if vote.priority == 0.0:
                    supp[index[vote.behavior], i] = True
        if m is Mode.IDLE or not live:
            continue
        if w is not None and w in index:
            weight[index[w], i] = 1.0
            if m is Mode.OVERRIDE:
                over[index[w], i] = True
            continue
        for b, share in vote_weights(pol.name, live, t).items():
            weight[index[b], i] += share
    return TickWeights(effector, pol.name, behaviors, ticks, live_m, count, weight, over, supp,
                       value, mode, clamped, "generic")  # fmt: skip


def vote_weights(policy: str, live: Sequence[Vote], t_ns: int) -> dict[str, float]:
    """Each behavior's share of the weight over the live votes of a tick with no named
    winner: the weights the policy itself uses where they are known (``plain_mean``: equal;
    ``rate_normalized``: ``p`` over the behavior's live-vote count; ``decay``: ``p`` times the
    vote's remaining life fraction), else the seed's ``p / sum p`` over the positive-priority
    votes; when no vote has a positive weight, each vote ``1/n``."""
    if policy == "plain_mean":
        ws = [1.0] * len(live)
    elif policy == "rate_normalized":
        counts: dict[str, int] = {}
        for v in live:
            counts[v.behavior] = counts.get(v.behavior, 0) + 1
        ws = [v.priority / counts[v.behavior] for v in live]
    elif policy == "decay":
        ws = [v.priority * max(0.0, 1.0 - (t_ns - v.arrival_ns) / v.lifetime_ns) for v in live]
    else:
        ws = [v.priority for v in live]
    total = math.fsum(w for w in ws if w > 0.0)
    out: dict[str, float] = {}
    if total > 0.0:
        for v, w in zip(live, ws, strict=True):
            if w > 0.0:
                out[v.behavior] = out.get(v.behavior, 0.0) + w / total
    else:
        for v in live:
            out[v.behavior] = out.get(v.behavior, 0.0) + 1.0 / len(live)
    return out


def replayed_view(tw: TickWeights) -> Replayed:
    """The outputs of ``tw`` as a :class:`Replayed` (for :func:`bbs_replay.replay.compare`)."""
    assert tw.value is not None and tw.mode is not None and tw.clamped is not None
    winners: list[str | None] = [None] * tw.n
    for j, i in zip(*np.nonzero(tw.override), strict=True):
        winners[int(i)] = tw.behaviors[int(j)]
    return Replayed(tw.policy, tw.effector, tw.ticks, tw.value, tw.mode, winners,
                    tw.count.sum(axis=0), tw.clamped, engine=tw.path)  # fmt: skip
