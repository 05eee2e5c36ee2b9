"""The batch engine and the tail every engine shares.

For a policy with a batch form, walk an effector's ticks in blocks of :data:`BLOCK_TICKS`:
the :class:`~bbs_replay.policies.batch.LiveWalker` gives each block's live sets (the policy's
live rule and supersede), the policy's batch form fuses them, and the ticks it defers are
fused by the per-tick policy; then the idle rule and the clamp are applied, vectorized, as
:func:`~bbs_replay.fusion.finish` does per tick. Bit-identical to the generic engine.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import PolicyError
from ..policies import Policy
from ..policies.batch import BlockOut, LiveTable, LiveWalker, np_bound
from ..records import Mode
from ..runlog import EffectorSpec
from .prepare import Prepared, VoteArrays
from .result import Replayed

BLOCK_TICKS = 8192  # ticks per live table: bounds the engine's memory whatever the run


def live_table(prep: Prepared, effector: str, policy: Policy) -> LiveTable:
    """The live table of a prepared effector's whole run under ``policy``'s live rule and
    supersede, its behavior rows those of :meth:`Prepared.behaviors_of` (the slot
    table's). Policies with the same live rule share it (the analyzers keep one)."""
    w = walker(prep.own_votes(effector), prep.specs[effector], prep.p_max, policy,
               prep.supersede)  # fmt: skip
    return w.table(prep.ticks[effector])


def walker(votes: VoteArrays, spec: EffectorSpec, p_max: float, policy: Policy,
           supersede: bool, rows: np.ndarray | None = None) -> LiveWalker:  # fmt: skip
    """A live walker over one effector's ``votes`` (its ``rows`` of them; default all)
    under ``policy``'s live rule and the run's ``supersede`` (the policy may force it)."""
    cols = {"behavior": votes.behavior, "value": votes.value, "priority": votes.priority,
            "lifetime": votes.lifetime_ns, "cast": votes.cast_ns, "arrival": votes.arrival_ns,
            "seq": votes.seq}  # fmt: skip
    return LiveWalker(spec.name, votes.names, cols, rows, p_max=p_max, lo=spec.lo, hi=spec.hi,
                      supersede=policy.uses_supersede(supersede),
                      consume_once=policy.live_rule == "consume_once")  # fmt: skip


class Collector:
    """Per-tick answers of a whole effector (value before idle/clamp, mode, live count,
    winner row) and the errors of the ticks the per-tick policy raised on."""

    def __init__(self, n: int, names: list[str]) -> None:
        self.out = BlockOut.empty(n)
        self.names = list(names)
        self.errors = 0
        self.first_error: str | None = None

    def block(self, b0: int, b1: int) -> BlockOut:
        o = self.out
        return BlockOut(o.raw[b0:b1], o.mode[b0:b1], o.n_live[b0:b1], o.winner[b0:b1],
                        o.defer[b0:b1])  # fmt: skip

    def winner_row(self, name: str | None) -> int:
        if name is None:
            return -1
        if name not in self.names:  # a policy may name something that did not vote
            self.names.append(name)
        return self.names.index(name)

    def error(self, message: str) -> None:
        self.errors += 1
        self.first_error = self.first_error or message


def per_tick(policy: Policy, table: LiveTable, i: int, include: np.ndarray | None,
             state: dict[str, Any], out: BlockOut, col: Collector) -> None:  # fmt: skip
    """Fuse tick ``i`` of ``table`` with the per-tick policy (a tick a batch form deferred)."""
    live = table.live(i, include)
    out.n_live[i] = len(live)
    try:
        f = policy.run(live, table.context(i, state))
    except PolicyError as err:
        col.error(str(err))
        out.raw[i], out.mode[i], out.winner[i] = 0.0, int(Mode.IDLE), -1
        return
    out.raw[i] = 0.0 if f.value is None else f.value
    out.mode[i] = int(f.mode)
    out.winner[i] = col.winner_row(f.winner)


def fuse_block(policy: Policy, table: LiveTable, include: np.ndarray, state: dict[str, Any],
               out: BlockOut, col: Collector) -> None:  # fmt: skip
    """The policy's batch form over one live table, then its deferred ticks per tick."""
    assert policy.batch is not None
    out.defer[:] = False
    policy.batch(table, include, state, out)
    for i in np.flatnonzero(out.defer).tolist():
        per_tick(policy, table, i, include, state, out, col)


def replay_batch(
    votes: VoteArrays,
    ticks: np.ndarray,
    spec: EffectorSpec,
    policy: Policy,
    *,
    p_max: float,
    supersede: bool,
    rows: np.ndarray | None = None,
) -> Replayed:
    """One effector's ``votes`` (its ``rows`` of them, default all, in ``(arrival, seq)``
    order) re-fused at ``ticks`` by ``policy``'s batch form, in blocks of
    :data:`BLOCK_TICKS`."""
    w = walker(votes, spec, p_max, policy, supersede, rows)
    n = len(ticks)
    col = Collector(n, votes.names)
    include = np.ones(len(votes.names), dtype=bool)
    state: dict[str, Any] = {}
    for b0 in range(0, n, BLOCK_TICKS):
        b1 = min(n, b0 + BLOCK_TICKS)
        out = col.block(b0, b1)
        if policy.walk is not None and policy.walk(w, ticks[b0:b1], include, state, out):
            continue
        fuse_block(policy, w.table(ticks[b0:b1]), include, state, out, col)
    return finish_all(policy.name, spec, ticks, col, "batch")


def fuse_table(
    table: LiveTable,
    spec: EffectorSpec,
    policy: Policy,
    *,
    include: np.ndarray | None = None,
    name: str | None = None,
    winners: bool = True,
) -> Replayed:
    """``policy``'s batch form over a whole live table, as if only the behaviors where
    ``include`` is true had voted (leave-one-out and Shapley coalitions use it: the live
    set of one behavior never depends on another's votes, so the table is shared).
    ``winners=False`` leaves ``winner`` empty (a coalition's values are what is used)."""
    n = len(table)
    col = Collector(n, table.behaviors)
    inc = np.ones(len(table.behaviors), dtype=bool) if include is None else include
    fuse_block(policy, table, inc, {}, col.out, col)
    return finish_all(name or policy.name, spec, table.ticks, col, "batch",
                      winners=None if winners else [])  # fmt: skip


def finish_all(name: str, spec: EffectorSpec, ticks: np.ndarray, col: Collector,
               engine: str, idle: np.ndarray | None = None,
               winners: list[str | None] | None = None) -> Replayed:  # fmt: skip
    """The idle rule and the clamp over every tick, vectorized: what ``fusion.finish``
    does tick by tick (hold: the previous output, the initial value before any). ``idle``:
    the ticks the policy answered no value (default: those of mode ``IDLE``)."""
    o = col.out
    raw, mode, n = o.raw, o.mode, len(ticks)
    out = np_bound(raw, spec.lo, spec.hi)
    clamped = out != raw
    idle = mode == int(Mode.IDLE) if idle is None else idle
    if idle.any():
        first = np_bound(np.array([spec.idle.value]), spec.lo, spec.hi)[0]
        if spec.idle.rule == "fixed":
            out[idle] = first
            clamped[idle] = first != spec.idle.value
        else:
            prev = np.maximum.accumulate(np.where(~idle, np.arange(n), -1))
            held = np.where(prev >= 0, out[np.maximum(prev, 0)], first)
            out = np.where(idle, held, out)
            clamped[idle] = False
            lead = np.flatnonzero(idle & (prev < 0))
            if lead.size:
                clamped[lead[0]] = first != spec.idle.value
    if winners is None:
        w = np.where(idle, -1, o.winner)
        names = np.array([None, *col.names], dtype=object)
        winners = names[w + 1].tolist()
    return Replayed(name, spec.name, ticks, out, mode, winners, o.n_live, clamped,
                    col.errors, col.first_error, engine=engine)  # fmt: skip
