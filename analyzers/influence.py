"""Behavior influence per effector and behavior (``docs/analyzers.md`` defines every metric).

    from analyzers.influence import influence_rows
    rows = influence_rows(log)                      # the live policy, the whole run
    rows = influence_rows(log, "priority_wta", window=Window(0, 30 * 10**9))

Every fusion is computed over the whole log (so the votes live at a window's start are
right); the metrics then average over the ticks in the window ``[start, end)``.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import polars as pl

from bbs_replay.errors import ConfigError
from bbs_replay.policies import Policy
from bbs_replay.replay import Prepared, prepare
from bbs_replay.runlog import RunLog
from bbs_replay.timeutil import MAX_NS

from .shapley import (
    BATCH_BUDGET,
    GENERIC_BUDGET,
    MAX_SHAPLEY,
    loo_generic,
    loo_table,
    shapley_generic,
    shapley_loo_slots,
    shapley_table,
)
from .ticks import TickWeights, live_table, on_slots, resolve, slot_table, tick_weights

NS = 1_000_000_000

#: the keys of one influence row, in order (``docs/json-outputs.md``)
ROW_KEYS = (
    "effector", "behavior", "policy", "ticks", "votes", "presence", "weight_share",
    "override_share", "suppressed_share", "loo_mean_abs", "shapley_mean", "shapley_mean_abs",
    "votes_per_tick", "vote_rate_hz", "mean_lifetime_s", "mean_priority", "refused_votes",
    "faults",
)  # fmt: skip


@dataclass(frozen=True)
class Window:
    """A time window ``[start_ns, end_ns)`` in log time (ns)."""

    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / NS

    def mask(self, t: np.ndarray) -> np.ndarray:
        return np.asarray((t >= self.start_ns) & (t < self.end_ns))


def columns(sel: np.ndarray) -> slice | np.ndarray:
    """Index the tick columns of ``sel``: every column as a slice (no copy) when the
    window holds every tick, as it usually does."""
    return slice(None) if sel.all() else sel


def log_window(log: RunLog) -> Window:
    """The whole log ``[start, end)``: ``end`` is the run's configured end (start +
    ``duration_ns``) when the last tick or arrival lies within one longest component period
    of it, else (a run that ended early, e.g. docked, or was interrupted) just after the last
    tick or arrival."""
    start = int(log.start_ns)
    last = int(log.end_ns)
    planned = start + int(log.config.duration_ns)
    if last < planned <= last + log.config.longest_period_ns():
        return Window(start, planned)
    return Window(start, max(last + 1, start + 1))


def resolve_window(log: RunLog, start_ns: int | None = None, end_ns: int | None = None) -> Window:
    """The window ``[start_ns, end_ns)`` (absolute log times; ``None``: the log's own bound)
    clipped to the log. A window that is empty or lies outside the log is a ConfigError."""
    whole = log_window(log)
    s = whole.start_ns if start_ns is None else start_ns
    e = whole.end_ns if end_ns is None else end_ns

    def sec(t: int) -> str:
        return f"{(t - whole.start_ns) / NS:g} s"

    if s >= whole.end_ns or e <= whole.start_ns:
        raise ConfigError(
            f"the window [{sec(s)}, {sec(e)}) lies outside the log, which spans "
            f"[0 s, {sec(whole.end_ns)})"
        )
    if e <= s:
        raise ConfigError(
            f"the window is empty: its end ({sec(e)}) must be after its start ({sec(s)})"
        )
    w = Window(max(s, whole.start_ns), min(e, whole.end_ns))
    t = log.outputs["t_ns"].to_numpy()
    if not w.mask(t).any():
        raise ConfigError(f"the window [{sec(w.start_ns)}, {sec(w.end_ns)}) holds no effector tick")
    return w


@dataclass
class EffectorInfluence:
    """One effector under one policy: the per-tick matrices, leave-one-out and Shapley."""

    tw: TickWeights
    loo: np.ndarray  # (nb, n) |v(all) - v(all - b)|
    phi: np.ndarray | None  # (nb, n) Shapley values, None when not computed
    shapley_note: str | None = None


def analyze_effector(
    prep: Prepared,
    effector: str,
    policy: str | Policy,
    *,
    shapley: bool = True,
    max_shapley: int = MAX_SHAPLEY,
) -> EffectorInfluence:
    pol = resolve(policy)
    tw = tick_weights(prep, effector, pol)
    nb = len(tw.behaviors)
    spec = prep.specs[effector]
    note: str | None = None
    phi: np.ndarray | None = None
    n_votes = sum(len(r) for r in prep.groups[effector].values())
    if pol.batch is not None:
        # the batch form over the shared live table, with masks (shapley.py)
        lt = live_table(prep, effector, pol)
        if shapley and nb <= max_shapley and on_slots(prep, pol):
            # Equation 1 over a slot table: every coalition fused at once, the
            # leave-one-out coalitions among them
            phi, loo = shapley_loo_slots(slot_table(prep, effector), spec, prep.p_max)
        else:
            loo = loo_table(lt, spec, pol, tw.value)
            if shapley and nb <= max_shapley and n_votes * (1 << nb) <= BATCH_BUDGET:
                phi = shapley_table(lt, spec, pol)
            elif shapley and nb <= max_shapley:
                note = (f"Shapley values under {pol.name!r} on {effector!r} skipped: "
                        f"{1 << nb} runs over {n_votes} votes exceed the budget")  # fmt: skip
    else:
        assert tw.value is not None
        loo = loo_generic(prep, effector, pol, tw.value, tw.behaviors)
        if shapley and nb <= max_shapley and n_votes * (1 << nb) <= GENERIC_BUDGET:
            phi = shapley_generic(prep, effector, pol, tw.behaviors)
        elif shapley and nb <= max_shapley:
            note = (f"Shapley values under {pol.name!r} on {effector!r} skipped: "
                    f"{1 << nb} replays of {n_votes} votes exceed the budget")  # fmt: skip
    if shapley and nb > max_shapley:
        note = (f"Shapley values on {effector!r} skipped: {nb} behaviors, exact values are "
                f"computed for at most {max_shapley}")  # fmt: skip
    return EffectorInfluence(tw, loo, phi, note)


def _mean(x: np.ndarray) -> np.ndarray:
    if x.shape[-1] == 0:
        return np.full(x.shape[:-1], np.nan)
    out: np.ndarray = x.mean(axis=-1)
    return out


@dataclass(frozen=True)
class TickTotals:
    """Per behavior row of a :class:`TickWeights` over the ticks of a window: ticks live,
    votes counted, the sum of its weights, override and suppressed ticks; and the window's
    ticks, and those of them where no vote was counted."""

    ticks: int
    live: np.ndarray
    counted: np.ndarray
    weight_sum: np.ndarray
    override: np.ndarray
    suppressed: np.ndarray
    idle: int


def tick_totals(tw: TickWeights, sel: np.ndarray) -> TickTotals | None:
    """:class:`TickTotals` of ``tw`` over the ticks ``sel``, in one compiled pass; None when
    the sum of the weights would not have numpy's bits (fewer than two behaviors, or a
    weight table not F-ordered: numpy then sums a row pairwise, not in tick order).

    Why a hand-written fast path: the report's means and the seed claim's totals were ten
    numpy reductions over strided (behaviors x ticks) tables, four of them after a cast or a
    fancy-index copy (``report_kernels.tick_totals``; the counts are integers, exact in any
    order, and the weights are added in numpy's order)."""
    nb = len(tw.behaviors)
    if nb < 2 or not tw.weight.flags.f_contiguous or tw.weight.dtype != np.float64:
        return None
    from .report_kernels import tick_totals as kernel

    npres, cnt = np.zeros(nb, dtype=np.int64), np.zeros(nb, dtype=np.int64)
    nover, nsupp = np.zeros(nb, dtype=np.int64), np.zeros(nb, dtype=np.int64)
    wsum = np.zeros(nb)
    idle = kernel(tw.live, tw.count, tw.weight, tw.override, tw.suppressed,
                  np.ascontiguousarray(sel, dtype=bool), npres, cnt, wsum, nover,
                  nsupp)  # fmt: skip
    return TickTotals(int(np.count_nonzero(sel)), npres, cnt, wsum, nover, nsupp, int(idle))


def rows_for(
    ei: EffectorInfluence, log: RunLog, window: Window, votes: pl.DataFrame | None = None
) -> list[dict[str, Any]]:
    """The influence rows of one effector and policy over ``window``."""
    tw = ei.tw
    sel = window.mask(tw.ticks)
    n_sel = int(sel.sum())
    cols = columns(sel)
    tot = tick_totals(tw, sel) if n_sel else None
    if tot is not None:  # the means below, from one pass (the same bits)
        presence, weight = tot.live / n_sel, tot.weight_sum / n_sel
        override, supp = tot.override / n_sel, tot.suppressed / n_sel
        counted, present = tot.counted, tot.live
    else:
        presence = _mean(tw.live[:, cols].astype(np.float64))
        weight = _mean(tw.weight[:, cols])
        override = _mean(tw.override[:, cols].astype(np.float64))
        supp = _mean(tw.suppressed[:, cols].astype(np.float64))
        counted = tw.count[:, cols].sum(axis=1)
        present = tw.live[:, cols].sum(axis=1)
    loo = _mean(ei.loo[:, cols])
    phi_mean = _mean(ei.phi[:, cols]) if ei.phi is not None else None
    phi_abs = _mean(np.abs(ei.phi[:, cols])) if ei.phi is not None else None
    stats = vote_stats(log, tw.effector, window, votes)
    events = event_counts(log, window)
    rows = []
    for j, b in enumerate(tw.behaviors):
        vs = stats.get(b, {})
        ev = events.get(b, {})
        rows.append({
            "effector": tw.effector,
            "behavior": b,
            "policy": tw.policy,
            "ticks": n_sel,
            "votes": int(vs.get("votes", 0)),
            "presence": float(presence[j]),
            "weight_share": float(weight[j]),
            "override_share": float(override[j]),
            "suppressed_share": float(supp[j]),
            "loo_mean_abs": float(loo[j]),
            "shapley_mean": None if phi_mean is None else float(phi_mean[j]),
            "shapley_mean_abs": None if phi_abs is None else float(phi_abs[j]),
            "votes_per_tick": float(counted[j] / present[j]) if present[j] else None,
            "vote_rate_hz": int(vs.get("votes", 0)) / window.duration_s,
            "mean_lifetime_s": vs.get("mean_lifetime_s"),
            "mean_priority": vs.get("mean_priority"),
            "refused_votes": int(ev.get("refused_vote", 0)),
            "faults": int(ev.get("fault", 0)),
        })  # fmt: skip
    return rows


T = TypeVar("T")
_STATS: dict[str, Any] = {}
_STATS_LOCK = threading.Lock()


def map_effectors(fn: Callable[[str], T], names: Sequence[str], *, threads: bool = True
                  ) -> list[T]:  # fmt: skip
    """``fn`` over the effectors ``names``, the results in their order. With ``threads`` and
    more than one core, in threads: each effector's heavy work is compiled kernels that
    release the GIL (live tables, Equation 1, Shapley values), so on two cores they overlap;
    the tables they share are behind locks (``ticks._cached``, :func:`vote_stats`). Only for
    code that is safe in two threads at once: the built-in policies, never a user's."""
    n = min(len(names), os.cpu_count() or 1) if threads else 1
    if n <= 1:
        return [fn(name) for name in names]
    with ThreadPoolExecutor(n, thread_name_prefix="bbs-effector") as pool:
        return list(pool.map(fn, names))


def vote_stats(
    log: RunLog, effector: str, window: Window, votes: pl.DataFrame | None = None
) -> dict[str, dict[str, Any]]:
    """Per behavior: votes on ``effector`` arriving in the window, their mean lifetime (s)
    and mean priority. (Computed for every effector at once, and kept for the latest
    votes frame and window.)"""
    df = log.votes if votes is None else votes
    key = (id(df), window)
    with _STATS_LOCK:  # the report's effectors run in threads (analyzers.report)
        return _vote_stats(df, key, window, effector)


def _vote_stats(
    df: pl.DataFrame, key: tuple[int, Window], window: Window, effector: str
) -> dict[str, dict[str, Any]]:
    if _STATS.get("key") != key:
        arr = df["arrival_ns"].to_numpy()  # sorted by (arrival_ns, seq)
        lo, hi = np.searchsorted(arr, [window.start_ns, window.end_ns], side="left")
        agg = (
            df.slice(int(lo), int(hi - lo))
            .group_by(["effector", "behavior"])
            .agg(
                pl.len().alias("votes"),
                # a lifetime of MAX_NS never ends (a ROS input with timeout 0 is imported so):
                # left out of the mean, which is null when no vote of the behavior expires
                (pl.col("lifetime_ns").filter(pl.col("lifetime_ns") < MAX_NS).mean() / NS)
                .alias("mean_lifetime_s"),
                pl.col("priority").mean().alias("mean_priority"),
            )
        )
        table: dict[str, dict[str, dict[str, Any]]] = {}
        for r in agg.to_dicts():
            table.setdefault(r["effector"], {})[r["behavior"]] = r
        _STATS.clear()
        _STATS.update(key=key, frame=df, table=table)
    out: dict[str, dict[str, Any]] = _STATS["table"].get(effector, {})
    return out


def event_counts(log: RunLog, window: Window) -> dict[str, dict[str, int]]:
    """Per component: ``refused_vote`` and ``fault`` events in the window."""
    ev = log.events
    if ev.height == 0:
        return {}
    agg = (
        ev.filter(pl.col("kind").is_in(["refused_vote", "fault"])
                  & (pl.col("t_ns") >= window.start_ns) & (pl.col("t_ns") < window.end_ns))
        .group_by(["component", "kind"]).len()
    )  # fmt: skip
    out: dict[str, dict[str, int]] = {}
    for r in agg.to_dicts():
        out.setdefault(r["component"], {})[r["kind"]] = int(r["len"])
    return out


def influence(
    log: RunLog,
    policy: str | Policy | None = None,
    *,
    window: Window | None = None,
    effectors: Sequence[str] | None = None,
    shapley: bool = True,
    prepared: Prepared | None = None,
) -> dict[str, EffectorInfluence]:
    """Per effector, the influence analysis of ``log`` under ``policy`` (default: the live
    one). ``window`` only restricts what :func:`rows_for` averages."""
    prep = prepared if prepared is not None else prepare(log, effectors=effectors)
    pol = policy if policy is not None else log.config.policy
    names = list(effectors) if effectors is not None else list(prep.specs)
    return {e: analyze_effector(prep, e, pol, shapley=shapley) for e in names}


def influence_rows(
    log: RunLog,
    policy: str | Policy | None = None,
    *,
    window: Window | None = None,
    effectors: Sequence[str] | None = None,
    shapley: bool = True,
) -> list[dict[str, Any]]:
    """:data:`ROW_KEYS` rows, one per effector and behavior, under ``policy``."""
    w = window if window is not None else log_window(log)
    res = influence(log, policy, effectors=effectors, shapley=shapley)
    return [r for ei in res.values() for r in rows_for(ei, log, w)]


def by_behavior(rows: Sequence[Mapping[str, Any]], key: str) -> dict[tuple[str, str], Any]:
    """``{(effector, behavior): row[key]}``, for tests and quick looks."""
    return {(r["effector"], r["behavior"]): r[key] for r in rows}
