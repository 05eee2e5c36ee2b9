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


def published(rep: Replayed, event_driven: bool) -> np.ndarray:
    """Which replayed ticks are outputs: all of them, except the idle ticks of an
    event-driven effector (it outputs nothing when its policy is idle)."""
    if not event_driven:
        return np.ones(len(rep.value), dtype=bool)
    out: np.ndarray = rep.mode != int(Mode.IDLE)
    return out


def matches_live(live: pl.DataFrame, rep: Replayed, event_driven: bool) -> bool:
    """Whether the replay's outputs (:func:`published`) are the live outputs: the same
    times and values, bit for bit."""
    keep = published(rep, event_driven)
    t, v = rep.t_ns[keep], np.ascontiguousarray(rep.value[keep])
    lt, lv = live["t_ns"].to_numpy(), np.ascontiguousarray(live["value"].to_numpy())
    return len(t) == len(lt) and bool(
        np.array_equal(t, lt) and np.array_equal(v.view(np.int64), lv.view(np.int64))
    )


def compare(
    live: pl.DataFrame,
    rep: Replayed,
    *,
    ticks_from: str = "logged",
    event_driven: bool = False,
) -> dict[str, Any]:
    """Replayed against live outputs of one effector at the same ticks (design issue 5).

    At other ticks than the logged ones (``ticks_from`` is ``"arrivals"`` or a period) there
    is no live value per tick: the difference keys are ``None``, and ``matches_live`` says
    whether the replay's outputs are the live ones all the same (times and values)."""
    n = len(rep.value)
    if ticks_from != "logged":
        return _unaligned(live, rep, ticks_from, event_driven)
    lv = live["value"].to_numpy()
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
        # no live outputs: nothing to compare, and no number may read as a perfect match
        "max_abs_diff": float(diff.max()) if n else None,
        "mean_abs_diff": float(diff.mean()) if n else None,
        "rms_diff": float(np.sqrt(np.mean(diff * diff))) if n else None,
        "frac_changed": float(changed.mean()) if n else None,
        "frac_changed_tol": float(changed_tol.mean()) if n else None,
        "first_divergence_ns": first,
        "frac_mode_changed": float((rep.mode != live_mode_codes).mean()) if n else None,
        "modes": modes,
        "live_modes": live_counts,
        "errors": rep.errors,
        "first_error": rep.first_error,
        "ticks_from": ticks_from,
        "published": int(published(rep, event_driven).sum()),
        "matches_live": matches_live(live, rep, event_driven),
    }


def _live_counts(live: pl.DataFrame) -> dict[str, int]:
    counts = dict.fromkeys((m.name for m in Mode), 0)
    vc = live["mode"].value_counts()
    for mname, cnt in zip(vc["mode"].to_list(), vc["count"].to_list(), strict=True):
        counts[mname] = int(cnt)
    return counts


def _unaligned(
    live: pl.DataFrame, rep: Replayed, ticks_from: str, event_driven: bool
) -> dict[str, Any]:
    return {
        "effector": rep.effector,
        "policy": rep.policy,
        "ticks": len(rep.value),
        "max_abs_diff": None,
        "mean_abs_diff": None,
        "rms_diff": None,
        "frac_changed": None,
        "first_divergence_ns": None,
        "frac_mode_changed": None,
        "modes": {m.name: int((rep.mode == int(m)).sum()) for m in Mode},
        "live_modes": _live_counts(live),
        "errors": rep.errors,
        "first_error": rep.first_error,
        "ticks_from": ticks_from,
        "published": int(published(rep, event_driven).sum()),
        "matches_live": matches_live(live, rep, event_driven) if live.height else None,
    }


def series(live: pl.DataFrame, rep: Replayed) -> pl.DataFrame:
    """The per-tick series of one effector and policy, for CSV/Parquet export. At ticks
    other than the logged ones, ``live_value`` is the latest live output at or before the
    tick (null before the first) and ``live_mode`` its mode."""
    names = {int(m): m.name for m in Mode}
    if len(live) != len(rep.value) or not np.array_equal(live["t_ns"].to_numpy(), rep.t_ns):
        lt = live["t_ns"].to_numpy()
        j = np.searchsorted(lt, rep.t_ns, side="right") - 1
        ok = j >= 0
        lv = live["value"].to_numpy()
        lm = live["mode"].to_list()
        held_v = [float(lv[k]) if o else None for k, o in zip(j.tolist(), ok.tolist(),
                                                             strict=True)]  # fmt: skip
        held_m = [lm[k] if o else None for k, o in zip(j.tolist(), ok.tolist(), strict=True)]
        return pl.DataFrame({
            "policy": [rep.policy] * len(rep.value),
            "effector": [rep.effector] * len(rep.value),
            "t_ns": rep.t_ns,
            "live_value": pl.Series(held_v, dtype=pl.Float64),
            "value": rep.value,
            "abs_diff": (pl.Series(held_v, dtype=pl.Float64) - pl.Series(rep.value)).abs(),
            "live_mode": pl.Series(held_m, dtype=pl.Utf8),
            "mode": [names[int(m)] for m in rep.mode.tolist()],
            "winner": pl.Series(rep.winner, dtype=pl.Utf8),
            "n_live": rep.n_live,
            "clamped": rep.clamped,
        })  # fmt: skip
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
