"""The batch engine: for a policy with a batch form (``weighted``) and one slot per behavior,
gather a (behaviors x ticks) slot table with ``searchsorted`` and let the policy fuse it in
blocks of ticks; then apply the idle rule and the clamp, vectorized, as
:func:`~bbs_replay.fusion.finish` does per tick. Bit-identical to the generic engine."""

from __future__ import annotations

import numpy as np

from ..policies import Policy
from ..policies.batch import BlockOut, SlotTable, np_bound
from ..records import Mode
from ..runlog import EffectorSpec
from .result import Replayed

BLOCK_TICKS = 8192  # ticks fused at once: keeps the (behaviors x ticks) temporaries in cache


def fuse_slots(
    table: SlotTable,
    spec: EffectorSpec,
    p_max: float,
    *,
    include: np.ndarray | None = None,
    policy: Policy | None = None,
    name: str | None = None,
) -> Replayed:
    """``policy`` (default ``weighted``) over a slot table, vectorized over ticks,
    bit-identical to the per-tick policy. ``include`` (a bool per behavior) re-fuses as if
    only those behaviors had voted: leave-one-out and Shapley values use it. Works through
    the ticks in blocks of :data:`BLOCK_TICKS`, so that its temporaries stay small whatever
    the run."""
    if policy is None:
        from ..policies import get_policy

        policy = get_policy("weighted")
    batch = policy.batch
    if batch is None:
        raise ValueError(f"policy {policy.name!r} has no batch form")
    name = name or policy.name
    n = len(table.ticks)
    block = BlockOut(np.empty(n), np.empty(n, dtype=np.int8), np.empty(n, dtype=np.int64),
                   np.full(n, -1, dtype=np.int64))  # fmt: skip
    for b0 in range(0, n, BLOCK_TICKS):
        batch(table, slice(b0, min(n, b0 + BLOCK_TICKS)), p_max, include, block)
    raw, mode, n_live, w_idx = block.raw, block.mode, block.n_live, block.winner_row
    # p*x can overflow to inf and inf/inf is NaN: the live effector refuses such a value
    # (run_policy) and holds idle, so the batch does the same, with the same message
    bad = np.flatnonzero(np.isnan(raw) & (mode != int(Mode.IDLE)))  # idle ticks: 0/0, unused
    errors, first_error = len(bad), None
    if errors:
        mode[bad] = int(Mode.IDLE)
        w_idx[bad] = -1
        first_error = (f"policy {name!r} returned nan on effector {spec.name!r} at "
                       f"t={int(table.ticks[bad[0]])} ns")  # fmt: skip
    out = np_bound(raw, spec.lo, spec.hi)
    clamped = out != raw
    idle = mode == int(Mode.IDLE)
    if idle.any():
        first = np_bound(np.array([spec.idle.value]), spec.lo, spec.hi)[0]
        if spec.idle.rule == "fixed":
            out[idle] = first
            clamped[idle] = first != spec.idle.value
        else:  # hold: the previous output, the initial value before any
            prev = np.maximum.accumulate(np.where(~idle, np.arange(n), -1))
            held = np.where(prev >= 0, out[np.maximum(prev, 0)], first)
            out = np.where(idle, held, out)
            clamped[idle] = False
            lead = np.flatnonzero(idle & (prev < 0))
            if lead.size:
                clamped[lead[0]] = first != spec.idle.value
    names = np.array([None, *table.behaviors], dtype=object)
    winner: list[str | None] = names[w_idx + 1].tolist()
    return Replayed(name, spec.name, table.ticks, out, mode, winner, n_live, clamped,
                    errors, first_error, engine="batch")  # fmt: skip
