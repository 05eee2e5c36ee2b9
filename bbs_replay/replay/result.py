"""What a replay gives: one effector re-fused under one policy, a row per logged tick."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Replayed:
    """One effector re-fused under one policy: a row per logged tick."""

    policy: str
    effector: str
    t_ns: np.ndarray
    value: np.ndarray
    mode: np.ndarray  # int8, Mode values
    winner: list[str | None]
    n_live: np.ndarray
    clamped: np.ndarray
    errors: int = 0
    first_error: str | None = None
    engine: str = "generic"

