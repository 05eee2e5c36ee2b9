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
