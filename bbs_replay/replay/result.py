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

    def window(self, start_ns: int | None, end_ns: int | None) -> Replayed:
        """The rows with ``start_ns <= t_ns < end_ns`` (``None``: unbounded)."""
        keep = np.ones(len(self.t_ns), dtype=bool)
        if start_ns is not None:
            keep &= self.t_ns >= start_ns
        if end_ns is not None:
            keep &= self.t_ns < end_ns
        idx = np.flatnonzero(keep)
        return Replayed(
            self.policy, self.effector, self.t_ns[idx], self.value[idx], self.mode[idx],
            [self.winner[i] for i in idx.tolist()], self.n_live[idx], self.clamped[idx],
            self.errors, self.first_error, self.engine,
        )  # fmt: skip
