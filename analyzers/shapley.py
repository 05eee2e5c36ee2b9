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

For Equation 1 with supersede (one slot per behavior) all coalitions of a tick are fused at
once by a compiled kernel (``shapley_kernel.py``): the sums of Equation 1 over each coalition
built by doubling, which adds its members' terms in behavior order as the replayer does, so
each coalition's output is the replayer's to the bit. For another policy
with a batch form each coalition is one run of it over the shared live table with only the
coalition's behaviors included (:func:`~bbs_replay.replay.fuse_table`: a behavior's live set
never depends on another's votes); for a policy without one, one replay of the prepared log
with only its behaviors' votes (:func:`~bbs_replay.replay.replay_prepared`).
"""

from __future__ import annotations

import math

import numpy as np

from bbs_replay.policies import Policy
from bbs_replay.policies.batch import LiveTable, SlotTable
from bbs_replay.replay import Prepared, fuse_table, replay_prepared
from bbs_replay.runlog import EffectorSpec

#: the most behaviors per effector for which exact Shapley values are computed (2^n coalitions)
MAX_SHAPLEY = 10
#: generic (per-coalition replay) Shapley only below this many vote-replays (votes x 2^n)
GENERIC_BUDGET = 4_000_000
#: the same for a policy's batch form over the shared live table (compiled: far cheaper)
BATCH_BUDGET = 400_000_000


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
        out[j] = np.abs(full - fuse_table(table, spec, policy, include=mask, winners=False).value)
    return out


def shapley_table(table: LiveTable, spec: EffectorSpec, policy: Policy) -> np.ndarray:
    """Exact Shapley values by one run of the batch form per coalition (masks)."""
    nb = len(table.behaviors)
    values = np.vstack([fuse_table(table, spec, policy, include=m, winners=False).value
                        for m in coalitions(nb)])  # fmt: skip
    phi: np.ndarray = shapley_matrix(nb) @ closeness(values)
    return phi


def shapley_slots(table: SlotTable, spec: EffectorSpec, p_max: float) -> np.ndarray:
    """Exact Shapley values (nb, n) of the ``weighted`` output over a slot table (the
    compiled kernel of ``shapley_kernel.py``: one pass over the ticks, every coalition's
    output the replayer's to the bit)."""
    return shapley_loo_slots(table, spec, p_max)[0]


def shapley_loo_slots(
    table: SlotTable, spec: EffectorSpec, p_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`shapley_slots` and the leave-one-out distances (:func:`loo_table`'s, to the
    bit), from the same pass: each coalition without one behavior is among those the kernel
    fuses. Why: a second pass per behavior over the live table cost about a fifth of a
    report's analysis."""
    from .shapley_kernel import shapley_weighted

    nb, n = table.live.shape
    if nb == 0:
        return np.zeros((0, n)), np.zeros((0, n))
    w = np.array([math.factorial(s) * math.factorial(nb - s - 1) / math.factorial(nb)
                  for s in range(nb)] + [0.0])  # fmt: skip
    phi = np.zeros((nb, n))
    loo = np.zeros((nb, n))
    first = _clip(spec.idle.value, spec.lo, spec.hi)
    shapley_weighted(np.ascontiguousarray(table.live), np.ascontiguousarray(table.priority),
                     np.ascontiguousarray(table.value), np.ascontiguousarray(table.src),
                     float(p_max), float(spec.lo), float(spec.hi), spec.idle.rule == "fixed",
                     float(first), w, phi, loo)  # fmt: skip
    return phi, loo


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
