"""Built-in fusion policies besides the seed's ``weighted`` (see ``docs/policies.md``).

Importing this module registers them.
"""

from __future__ import annotations

from collections.abc import Sequence

from .fusion import FuseContext, Fusion, plain_mean, policy, weighted
from .records import Mode
from .vote import Vote


@policy(
    "weighted_accumulate",
    "weighted, no supersede: every live vote counts (fast behaviors over-count)",
    supersede=False,
)
def weighted_accumulate(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """Equation 1 over every live vote, several per behavior: shows the fast-behavior bias."""
    return weighted(live, ctx)


@policy("plain_mean", "the unweighted mean of every live vote, priorities ignored")
def plain_mean_policy(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """The mean of all live values; priorities (and so overrides) play no part."""
    if not live:
        return Fusion(None, Mode.IDLE)
    return Fusion(plain_mean(live), Mode.FUSED)


@policy("priority_wta", "winner takes all: the highest-priority live vote alone (twist_mux style)")
def priority_wta(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """The live vote of highest priority decides alone; ties go to the latest arrival
    (largest ``(arrival, seq)``), as a multiplexer such as twist_mux picks its input.
    Mode ``OVERRIDE`` when the winner has ``p_max``, ``FALLBACK`` when it has priority 0,
    else ``FUSED``."""
    if not live:
        return Fusion(None, Mode.IDLE)
    top = max(live, key=lambda v: (v.priority, v.arrival_ns, v.seq))
    return Fusion(top.value, _mode_of(top.priority, ctx.p_max), top.behavior)


def _mode_of(priority: float, p_max: float) -> Mode:
    if priority == p_max:
        return Mode.OVERRIDE
    return Mode.FUSED if priority > 0.0 else Mode.FALLBACK
