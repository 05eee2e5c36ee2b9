"""Comparison of a replay with the live outputs, and the per-tick frames for export."""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

from ..errors import ConfigError
from ..records import Mode
from .result import Replayed

#: ``frac_changed_tol`` counts ticks with ``|d| > CHANGE_TOL * max(1, |live|)``
CHANGE_TOL = 1e-9

OPEN_LOOP_NOTE = (
    "replay is open-loop: the logged votes were cast while the robot followed the live "
    "outputs, so differences after the first divergence say what the effector would have "
    "commanded, not where the robot would have gone"
)


def compare(live: pl.DataFrame, rep: Replayed) -> dict[str, Any]:
    """Replayed against live outputs of one effector at the same ticks (design issue 5)."""
    lv = live["value"].to_numpy()
    n = len(rep.value)
    if len(lv) != n:
        raise ConfigError(f"effector {rep.effector!r}: {len(lv)} live ticks, {n} replayed")
    diff = np.abs(rep.value - lv)
    # bit-level: 0.0 against -0.0 counts as a change, as a different bit pattern does
    changed = np.ascontiguousarray(rep.value).view(np.int64) != np.ascontiguousarray(lv).view(
        np.int64
    )
    # beside the bit-level change, a change beyond rounding noise (CHANGE_TOL, relative)
    changed_tol = diff > CHANGE_TOL * np.maximum(1.0, np.abs(lv))
    first = int(rep.t_ns[np.argmax(changed)]) if changed.any() else None
    names = {int(m): m.name for m in Mode}
    modes = {m.name: int((rep.mode == int(m)).sum()) for m in Mode}
    live_modes = live["mode"].value_counts()
    live_counts = dict.fromkeys(names.values(), 0)
    for mname, cnt in zip(live_modes["mode"].to_list(), live_modes["count"].to_list(),
                          strict=True):  # fmt: skip
        live_counts[mname] = int(cnt)
    live_mode_codes = (
        live["mode"]
        .replace_strict({m.name: int(m) for m in Mode}, default=0, return_dtype=pl.Int8)
        .to_numpy()
    )
    return {
        "effector": rep.effector,
        "policy": rep.policy,
        "ticks": n,
        "max_abs_diff": float(diff.max()) if n else 0.0,
        "mean_abs_diff": float(diff.mean()) if n else 0.0,
        "rms_diff": float(np.sqrt(np.mean(diff * diff))) if n else 0.0,
        "frac_changed": float(changed.mean()) if n else 0.0,
        "frac_changed_tol": float(changed_tol.mean()) if n else 0.0,
        "first_divergence_ns": first,
        "frac_mode_changed": float((rep.mode != live_mode_codes).mean()) if n else 0.0,
        "modes": modes,
        "live_modes": live_counts,
        "errors": rep.errors,
        "first_error": rep.first_error,
    }


def series(live: pl.DataFrame, rep: Replayed) -> pl.DataFrame:
    """The per-tick series of one effector and policy, for CSV/Parquet export."""
    names = {int(m): m.name for m in Mode}
    return pl.DataFrame({
        "policy": [rep.policy] * len(rep.value),
        "effector": [rep.effector] * len(rep.value),
        "t_ns": rep.t_ns,
        "live_value": live["value"].to_numpy(),
        "value": rep.value,
        "abs_diff": np.abs(rep.value - live["value"].to_numpy()),
        "live_mode": live["mode"].to_list(),
        "mode": [names[int(m)] for m in rep.mode.tolist()],
        "winner": pl.Series("winner", rep.winner, dtype=pl.Utf8),
        "n_live": rep.n_live,
        "clamped": rep.clamped,
    })  # fmt: skip


def outputs_frame(rep: Replayed) -> pl.DataFrame:
    """A replay in the shape of the log's ``outputs`` frame (for analyzers)."""
    names = {int(m): m.name for m in Mode}
    return pl.DataFrame({
        "effector": [rep.effector] * len(rep.value),
        "t_ns": rep.t_ns,
        "value": rep.value,
        "mode": [names[int(m)] for m in rep.mode.tolist()],
        "n_live": rep.n_live,
        "winner": rep.winner,
        "clamped": rep.clamped,
    }, schema_overrides={"winner": pl.Utf8, "t_ns": pl.Int64})  # fmt: skip
