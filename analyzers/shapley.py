"""Leave-one-out effects and exact Shapley values of an effector's output.

The game at each tick: the players are the behaviors that voted on the effector, and a
coalition ``S`` is worth how close the output re-fused as if only the behaviors in ``S`` had
voted (same ticks, same idle rule and clamp) comes to the output that was produced:

    w(S) = -|out(S) - out(all)|        (out(∅) is the idle output)

The Shapley value of behavior ``b`` is

    phi_b = sum over S ∌ b of |S|! (n - |S| - 1)! / n! * (w(S ∪ {b}) - w(S))

and the values add up to ``|out(all) - out(∅)|`` at every tick. A behavior gets a positive
value for bringing the output to what it was, a negative one for pulling away from it. This
baseline is chosen so that an overriding behavior is never credited below the one it
overrides: a ``p_max`` e-stop holding the output at 0 (the idle value) against a behavior
voting 1 gets +0.5 and the overridden behavior -0.5 (measured from the idle output instead,
the signs would invert: the e-stop "moved" nothing). See ``docs/analyzers.md``.

With ``n`` behaviors that takes ``2^n`` coalitions per tick, so exact values are computed for
at most :data:`MAX_SHAPLEY` behaviors per effector.

For Equation 1 with supersede (one slot per behavior) all coalitions are fused at once,
vectorized over coalitions and ticks: the sums of Equation 1 become the slot table's rows
summed over each coalition (built by doubling), in blocks of ticks. (These sums are not in the
replayer's bit-exact order; they agree with it to rounding, about 1e-15.) For another policy
with a batch form each coalition is one run of it over the shared live table with only the
coalition's behaviors included (:func:`~bbs_replay.replay.fuse_table`: a behavior's live set
never depends on another's votes); for a policy without one, one replay of the prepared log
with only its behaviors' votes (:func:`~bbs_replay.replay.replay_prepared`).
"""

from __future__ import annotations

import math

import numpy as np

from bbs_replay.policies import Policy
from bbs_replay.policies.batch import LiveTable, SlotTable, override_key
from bbs_replay.replay import Prepared, fuse_table, replay_prepared
from bbs_replay.runlog import EffectorSpec

#: the most behaviors per effector for which exact Shapley values are computed (2^n coalitions)
MAX_SHAPLEY = 10
#: generic (per-coalition replay) Shapley only below this many vote-replays (votes x 2^n)
GENERIC_BUDGET = 4_000_000
#: the same for a policy's batch form over the shared live table (compiled: far cheaper)
BATCH_BUDGET = 400_000_000
_BLOCK_CELLS = 1 << 17


def closeness(out: np.ndarray) -> np.ndarray:
    """The game's worth of each coalition (rows of ``out``, the last the grand coalition):
    ``-|v(S) - v(all)|``, how close the output with only ``S`` voting comes to the output
    that was produced."""
    return np.asarray(-np.abs(out - out[-1:]))


def coalitions(nb: int) -> np.ndarray:
    """The (2^nb, nb) membership matrix: row ``k`` holds behavior ``j`` iff bit ``j`` of k."""
    k = np.arange(1 << nb, dtype=np.int64)
    return ((k[:, None] >> np.arange(nb)) & 1).astype(bool)


def shapley_matrix(nb: int) -> np.ndarray:
    """``C`` (nb, 2^nb) with ``phi = C @ v``: ``C[b, S] = w(|S|-1)`` if ``b in S`` else
    ``-w(|S|)``, ``w(s) = s! (nb-s-1)! / nb!``."""
    m = coalitions(nb)
    size = m.sum(axis=1)
    w = np.array([math.factorial(s) * math.factorial(nb - s - 1) / math.factorial(nb)
                  for s in range(nb)] + [0.0])  # fmt: skip
    c: np.ndarray = np.where(m.T, w[np.maximum(size - 1, 0)][None, :], -w[size][None, :])
    return c


def loo_table(
    table: LiveTable, spec: EffectorSpec, policy: Policy, full: np.ndarray | None = None
) -> np.ndarray:
    """``|v(all) - v(all without b)|`` per behavior and tick (the batch form over the live
    table, with masks); ``full`` is ``v(all)`` if already fused."""
    nb = len(table.behaviors)
    if full is None:
        full = fuse_table(table, spec, policy).value
    out = np.zeros((nb, len(table.ticks)))
    for j in range(nb):
        mask = np.ones(nb, dtype=bool)
        mask[j] = False
        out[j] = np.abs(full - fuse_table(table, spec, policy, include=mask).value)
    return out


def shapley_table(table: LiveTable, spec: EffectorSpec, policy: Policy) -> np.ndarray:
    """Exact Shapley values by one run of the batch form per coalition (masks)."""
    nb = len(table.behaviors)
    values = np.vstack([fuse_table(table, spec, policy, include=m).value
                        for m in coalitions(nb)])  # fmt: skip
    phi: np.ndarray = shapley_matrix(nb) @ closeness(values)
    return phi


def _subset_sums(x: np.ndarray) -> np.ndarray:
    """``out[k] = sum of x[j] over the bits j of k`` (2^nb, m), by doubling: the coalitions
    with highest bit ``j`` are those below ``2^j`` plus ``x[j]``. No BLAS: on a busy machine
    its threads cost more than these few additions."""
    nb, m = x.shape
    out = np.zeros((1 << nb, m))
    for j in range(nb):
        h = 1 << j
        np.add(out[:h], x[j], out=out[h : 2 * h])
    return out


def _phi(out: np.ndarray, nb: int) -> np.ndarray:
    """Shapley values (nb, m) from the coalition values ``out`` (2^nb, m)."""
    m = out.shape[1]
    w = np.array([math.factorial(s) * math.factorial(nb - s - 1) / math.factorial(nb)
                  for s in range(nb)])  # fmt: skip
    size = coalitions(nb).sum(axis=1)
    phi = np.zeros((nb, m))
    for j in range(nb):
        h = 1 << j
        v = out.reshape(-1, 2, h, m)  # axis 1: bit j clear / set
        sz = size.reshape(-1, 2, h)[:, 0, :].reshape(-1)  # |S| of the coalitions without j
        diff = (v[:, 1] - v[:, 0]).reshape(-1, m)
        phi[j] = w[sz] @ diff
    return phi


def shapley_slots(table: SlotTable, spec: EffectorSpec, p_max: float) -> np.ndarray:
    """Exact Shapley values (nb, n) of the ``weighted`` output over a slot table."""
    nb, n = table.live.shape
    if nb == 0:
        return np.zeros((0, n))
    k = 1 << nb
    block = max(1, _BLOCK_CELLS // k)
    lo, hi = spec.lo, spec.hi
    first = _clip(spec.idle.value, lo, hi)
    held = np.full(k, first)  # hold rule: each coalition's last non-idle output so far
    phi = np.zeros((nb, n))
    for a in range(0, n, block):
        b = min(n, a + block)
        live = table.live[:, a:b]
        pri = table.priority[:, a:b]
        val = table.value[:, a:b]
        pw = np.where(live & (pri > 0.0), pri, 0.0)
        num = _subset_sums(pw * val)
        den = _subset_sums(pw)
        cnt = _subset_sums(live.astype(np.float64))
        tot = _subset_sums(np.where(live, val, 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            raw = np.where(den > 0.0, num / den, tot / cnt)
        # the override: the live p_max vote with the largest (arrival, seq), which is the
        # largest vote row; only the ticks where some p_max vote is live need it
        over = live & (pri == p_max)
        hit = np.flatnonzero(over.any(axis=0))
        if hit.size:
            okey = override_key(live[:, hit], pri[:, hit], table.src[:, a:b][:, hit], p_max)
            vh = val[:, hit]
            best = np.full((k, hit.size), -1, dtype=np.int64)
            bval = np.zeros((k, hit.size))
            for j in range(nb):  # by doubling, as in _subset_sums
                h = 1 << j
                upd = okey[j][None, :] > best[:h]
                best[h : 2 * h] = np.where(upd, okey[j][None, :], best[:h])
                bval[h : 2 * h] = np.where(upd, vh[j][None, :], bval[:h])
            raw[:, hit] = np.where(best >= 0, bval, raw[:, hit])
        out = np.clip(raw, lo, hi)
        idle = cnt == 0.0  # (an override needs a live vote)
        if spec.idle.rule == "fixed":
            out[idle] = first
        else:
            for kk in np.flatnonzero(idle.any(axis=1)).tolist():
                row, gaps = out[kk], idle[kk]
                where_idle = np.flatnonzero(gaps)
                if where_idle.size == b - a:
                    row[:] = held[kk]
                    continue
                busy = np.flatnonzero(~gaps)
                prev = np.searchsorted(busy, where_idle) - 1
                row[where_idle] = np.where(prev >= 0, row[busy[np.maximum(prev, 0)]], held[kk])
            held = out[:, -1].copy()
        phi[:, a:b] = _phi(closeness(out), nb)
    return phi


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def loo_generic(prep: Prepared, effector: str, policy: Policy, base: np.ndarray,
                behaviors: list[str]) -> np.ndarray:  # fmt: skip
    """``|v(all) - v(all without b)|``, one replay per behavior with the others only."""
    out = np.zeros((len(behaviors), len(base)))
    for j, b in enumerate(behaviors):
        rest = [x for x in behaviors if x != b]
        out[j] = np.abs(base - replay_prepared(prep, effector, policy, behaviors=rest).value)
    return out


def shapley_generic(prep: Prepared, effector: str, policy: Policy, behaviors: list[str]
                    ) -> np.ndarray:  # fmt: skip
    """Exact Shapley values by one replay per coalition (only its behaviors' votes)."""
    nb = len(behaviors)
    mem = coalitions(nb)
    values = []
    for row in mem:
        keep = [b for b, k in zip(behaviors, row.tolist(), strict=True) if k]
        values.append(replay_prepared(prep, effector, policy, behaviors=keep).value)
    v = closeness(np.vstack(values))
    phi: np.ndarray = shapley_matrix(nb) @ v
    return phi
