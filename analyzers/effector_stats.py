"""Per-effector statistics: disagreement among live votes, chatter, idle/clamped fractions and
time in each fusion mode (``docs/analyzers.md``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from bbs_replay.policies.batch import SlotTable
from bbs_replay.records import Mode

from .influence import EffectorInfluence, Window

#: keys of one ``effectors`` entry (``docs/json-outputs.md``)
EFFECTOR_KEYS = (
    "effector", "policy", "ticks", "conflict_frac", "disagreement_std", "disagreement_range",
    "total_variation", "mode_switches", "winner_switches", "idle_frac", "clamped_frac", "modes",
)  # fmt: skip


def disagreement(table: SlotTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per tick, over one vote set, the **counted votes**: each behavior's latest live vote
    (the supersede live set) with a positive priority, or every live vote when none has one
    (the votes Equation 1 combines). Returns whether two or more votes are counted, the
    weighted standard deviation of their values (weights: their priorities; equal weights
    when all are zero) and their range (max - min)."""
    live, pri, val = table.live, table.priority, table.value
    if live.shape[1] >= 2 and all(a.flags.c_contiguous for a in (live, pri, val)):
        # one compiled pass instead of a dozen (behaviors x ticks) temporaries; the same
        # sums in the same order as numpy's for C-ordered tables of two ticks or more
        # (report_kernels.py)
        from . import report_kernels

        n_t = live.shape[1]
        conflict, std_k, rng_k = np.empty(n_t, bool), np.empty(n_t), np.empty(n_t)
        report_kernels.disagreement(live, pri, val, conflict, std_k, rng_k)
        return conflict, std_k, rng_k
    return disagreement_numpy(live, pri, val)


def disagreement_numpy(
    live: np.ndarray, pri: np.ndarray, val: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`disagreement`'s definition in numpy (the form the compiled pass replaces; with
    fewer than two ticks numpy's sums over the behaviors may go pairwise, so it is used
    then)."""
    pos = live & (pri > 0.0)
    counted = np.where(pos.any(axis=0), pos, live)
    n = counted.sum(axis=0)
    w = np.where(pos.any(axis=0), np.where(pos, pri, 0.0), live.astype(np.float64))
    sw = w.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (w * val).sum(axis=0) / sw
        var = (w * (val - mean) ** 2).sum(axis=0) / sw
    std = np.sqrt(np.maximum(np.nan_to_num(var), 0.0))
    hi = np.where(counted, val, -np.inf).max(axis=0, initial=-np.inf)
    lo = np.where(counted, val, np.inf).min(axis=0, initial=np.inf)
    rng = np.where(n > 0, hi - lo, 0.0)
    return n >= 2, std, rng


def effector_stats(
    ei: EffectorInfluence, table: SlotTable | None, window: Window
) -> dict[str, Any]:
    """The statistics of one effector under one policy, over the ticks in ``window``."""
    tw = ei.tw
    sel = window.mask(tw.ticks)
    n = int(sel.sum())
    out: dict[str, Any] = {"effector": tw.effector, "policy": tw.policy, "ticks": n}
    if table is not None and len(table.behaviors):
        conflict, std, rng = disagreement(table)
        c = conflict[sel]
        out["conflict_frac"] = float(c.mean()) if n else None
        out["disagreement_std"] = float(std[sel][c].mean()) if c.any() else 0.0
        out["disagreement_range"] = float(rng[sel][c].mean()) if c.any() else 0.0
    else:
        out |= {"conflict_frac": 0.0, "disagreement_std": 0.0, "disagreement_range": 0.0}
    assert tw.value is not None and tw.mode is not None and tw.clamped is not None
    value, mode = tw.value[sel], tw.mode[sel]
    out["total_variation"] = float(np.abs(np.diff(value)).sum()) if n > 1 else 0.0
    out["mode_switches"] = int((mode[1:] != mode[:-1]).sum()) if n > 1 else 0
    lead = leaders(tw.weight)[sel]
    out["winner_switches"] = int((lead[1:] != lead[:-1]).sum()) if n > 1 else 0
    out["idle_frac"] = float((mode == int(Mode.IDLE)).mean()) if n else None
    out["clamped_frac"] = float(tw.clamped[sel].mean()) if n else None
    out["modes"] = {m.name: (float((mode == int(m)).mean()) if n else None) for m in Mode}
    return out


def leaders(weight: np.ndarray) -> np.ndarray:
    """Per tick, the row of the behavior with the largest weight (the first in name order on
    ties; the override winner in an override), or -1 at idle ticks."""
    if weight.shape[0] == 0:
        return np.full(weight.shape[1], -1, dtype=np.int64)
    from . import report_kernels  # one compiled pass, no argmax and max passes

    out = np.empty(weight.shape[1], dtype=np.int64)
    report_kernels.leaders(weight, out)
    return out


def leaders_numpy(weight: np.ndarray) -> np.ndarray:
    """:func:`leaders` in numpy (the form the compiled pass replaces, for the tests)."""
    if weight.shape[0] == 0:
        return np.full(weight.shape[1], -1, dtype=np.int64)
    top = weight.argmax(axis=0)
    return np.where(weight.max(axis=0) > 0.0, top, -1)
