"""Per-tick influence matrices: for one effector under one policy, which behaviors were live at
each tick, how much of the output each one produced (the policy's own attribution), who
overrode, whose zero-priority vote was ignored. Everything the report aggregates starts from a
:class:`TickWeights` (``docs/analyzers.md`` has the definitions).

The policy decides how: its :class:`~bbs_replay.policies.Attribution` gives the shares per
tick, vectorized where the policy runs vectorized (``slots``: over a supersede slot table;
``table``: Equation-1 attributions over the policy's live table, compiled; ``intervals``:
the same over vote intervals for a policy without a batch form), else tick by tick beside
the live engine (``generic``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from bbs_replay.policies import Policy, Shares, get_policy
from bbs_replay.policies.batch import LiveTable, SlotTable
from bbs_replay.records import Mode
from bbs_replay.replay import (
    Prepared,
    Replayed,
    fuse_table,
    generic_ticks,
    replay_prepared,
)
from bbs_replay.replay import live_table as build_live_table

T = TypeVar("T")


@dataclass
class TickWeights:
    """One effector under one policy, a column per tick and a row per behavior (name order).

    ``weight[j, i]`` is behavior ``j``'s share of the output at tick ``i`` as the policy
    attributes it (each non-idle column sums to 1, idle columns are 0); ``count`` the number
    of its votes the policy counted there (1 with supersede), ``live`` whether it had one.
    ``attribution`` names the attribution used and ``generic_attribution`` says whether the
    policy declared none.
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
    attribution: str = ""
    generic_attribution: bool = False
    errors: int = 0  # ticks where the policy failed (held idle there)
    first_error: str | None = None

    @property
    def n(self) -> int:
        return len(self.ticks)


def resolve(policy: str | Policy) -> Policy:
    return get_policy(policy) if isinstance(policy, str) else policy


def _tw(prep: Prepared, effector: str, pol: Policy, sh: Shares, rep: Replayed | None,
        path: str) -> TickWeights:  # fmt: skip
    attr = pol.attributes
    return TickWeights(
        effector, pol.name, prep.behaviors_of(effector), prep.ticks[effector], sh.live,
        sh.count, sh.weight, sh.override, sh.suppressed,
        None if rep is None else rep.value, None if rep is None else rep.mode,
        None if rep is None else rep.clamped, path, attr.name, attr.generic,
        0 if rep is None else rep.errors, None if rep is None else rep.first_error,
    )  # fmt: skip


def tick_weights(
    prep: Prepared, effector: str, policy: str | Policy, *, outputs: bool = True
) -> TickWeights:
    """The per-tick matrices of ``effector`` under ``policy``. With ``outputs`` the policy's
    outputs are computed too (the replayer's, at the logged ticks)."""
    pol = resolve(policy)
    attr = pol.attributes
    if attr.equation1 and pol.batch is not None:
        # Equation 1 over the policy's shared live table, compiled (any live rule)
        lt = live_table(prep, effector, pol)
        out = fuse_table(lt, prep.specs[effector], pol) if outputs else None
        sh = attr.on_table(lt)
        if out is not None:  # a tick the policy refused (an overflow) is idle: no shares
            idle = out.mode == int(Mode.IDLE)
            if idle.any():
                sh.weight[:, idle], sh.override[:, idle], sh.suppressed[:, idle] = 0, 0, 0
        return _tw(prep, effector, pol, sh, out, "slots" if on_slots(prep, pol) else "table")
    if attr.equation1 and not pol.uses_supersede(prep.supersede):
        sh = _intervals(prep, effector, pol)
        out = replay_prepared(prep, effector, pol) if outputs else None
        return _tw(prep, effector, pol, sh, out, "intervals")
    return _generic(prep, effector, pol)


def on_slots(prep: Prepared, pol: Policy) -> bool:
    """Whether ``pol`` is Equation 1 over one slot per behavior with lifetimes, so that the
    slot table's vectorized attribution and Shapley values apply."""
    return (pol.batch is not None and pol.attributes.equation1 and pol.live_rule == "lifetime"
            and pol.uses_supersede(prep.supersede))  # fmt: skip


_TABLES: dict[str, object] = {}
_TABLES_LOCK = threading.Lock()


def _cached(prep: Prepared, key: tuple[object, ...], build: Callable[[], T]) -> T:
    """Tables kept for the latest prepared log: several analyses and policies use the same
    table, which depends on the votes, groups and ticks (and the live rule) only."""
    pkey = (id(prep.arrays), id(prep.groups), id(prep.ticks))
    with _TABLES_LOCK:  # the report's effectors run in threads (analyzers.report)
        if _TABLES.get("key") != pkey:
            _TABLES.clear()
            _TABLES["key"] = pkey
            _TABLES["refs"] = (prep.arrays, prep.groups, prep.ticks)  # keep the ids alive
        tables = _TABLES.setdefault("tables", {})
        assert isinstance(tables, dict)
        if key in tables:
            found: T = tables[key]
            return found
    made = build()  # outside the lock: builds overlap; two of one key give the same table
    with _TABLES_LOCK:
        out: T = tables.setdefault(key, made)
    return out


def slot_table(prep: Prepared, effector: str) -> SlotTable:
    """``prep.slot_table(effector)``, shared (see :func:`_cached`)."""
    return _cached(prep, ("slots", effector), lambda: prep.slot_table(effector))


def live_table(prep: Prepared, effector: str, pol: Policy) -> LiveTable:
    """The effector's live table under ``pol``'s live rule and supersede, shared by every
    policy with the same ones (see :func:`_cached`)."""
    key = ("live", effector, pol.live_rule, pol.uses_supersede(prep.supersede))
    return _cached(prep, key, lambda: build_live_table(prep, effector, pol))


def _intervals(prep: Prepared, effector: str, pol: Policy) -> Shares:
    groups = prep.groups[effector]
    lut = np.zeros(len(prep.arrays.names), dtype=np.int64)
    for j, c in enumerate(groups):
        lut[c] = j
    v = prep.votes_of(effector)
    return pol.attributes.on_intervals(
        prep.ticks[effector], lut[v.behavior], v.arrival_ns, v.lifetime_ns, v.priority,
        len(groups), consume_once=pol.live_rule == "consume_once", p_max=prep.p_max,
    )  # fmt: skip


def _generic(prep: Prepared, effector: str, pol: Policy) -> TickWeights:
    ticks = prep.ticks[effector]
    behaviors = prep.behaviors_of(effector)
    index = {b: j for j, b in enumerate(behaviors)}
    votes = prep.votes_of(effector).to_votes()
    spec = prep.specs[effector]
    attr = pol.attributes
    nb, n = len(behaviors), len(ticks)
    live_m = np.zeros((nb, n), dtype=bool)
    count = np.zeros((nb, n), dtype=np.int64)
    weight = np.zeros((nb, n))
    over = np.zeros((nb, n), dtype=bool)
    supp = np.zeros((nb, n), dtype=bool)
    value = np.empty(n)
    mode = np.empty(n, dtype=np.int8)
    clamped = np.empty(n, dtype=bool)
    errors, first_error = 0, None
    for tk in generic_ticks(votes, ticks, spec, pol, p_max=prep.p_max,
                            supersede=pol.uses_supersede(prep.supersede),
                            env=prep.env.get(effector)):  # fmt: skip
        i, live, m = tk.index, tk.live, tk.mode
        value[i], mode[i], clamped[i] = tk.value, int(m), tk.clamped
        if tk.error is not None:
            errors += 1
            first_error = first_error or tk.error
        for vote in live:
            j = index[vote.behavior]
            live_m[j, i] = True
            count[j, i] += 1
        if m is Mode.OVERRIDE and tk.winner in index:
            over[index[tk.winner], i] = True
        shares = attr.shares(live, tk.context, tk.fusion)
        for b, share in shares.items():
            weight[index[b], i] += share
        if shares:  # suppressed: a live zero-priority vote the policy gave no share
            for vote in live:
                if vote.priority == 0.0 and shares.get(vote.behavior, 0.0) == 0.0:
                    supp[index[vote.behavior], i] = True
    sh = Shares(live_m, count, weight, over, supp)
    rep = Replayed(pol.name, effector, ticks, value, mode, [], count.sum(axis=0), clamped,
                   errors, first_error)  # fmt: skip
    return _tw(prep, effector, pol, sh, rep, "generic")


def replayed_view(tw: TickWeights) -> Replayed:
    """The outputs of ``tw`` as a :class:`Replayed` (for :func:`bbs_replay.replay.compare`)."""
    assert tw.value is not None and tw.mode is not None and tw.clamped is not None
    winners: list[str | None] = [None] * tw.n
    for j, i in zip(*np.nonzero(tw.override), strict=True):
        winners[int(i)] = tw.behaviors[int(j)]
    return Replayed(tw.policy, tw.effector, tw.ticks, tw.value, tw.mode, winners,
                    tw.count.sum(axis=0), tw.clamped, engine=tw.path)  # fmt: skip
