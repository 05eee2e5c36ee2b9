"""Time series for the report's plots, cut from the analyses the report itself averages
(:class:`analyzers.report.ReportData`): nothing here fuses or attributes again.

- :func:`logged_output`: an effector's live output as logged, over the window;
- :func:`policy_output`: its output re-fused under a policy (``TickWeights.value``);
- :func:`override_spans`: the spans where one behavior held the max-priority override;
- :func:`influence_bins`: the policy's attribution (``TickWeights.weight``) averaged over
  time bins, so that the tick-weighted mean of the bins is the row's ``weight_share``;
- :func:`decimate`: at most a given number of points per line, keeping each bucket's first,
  lowest, highest and last point (the line's envelope survives).

Times are seconds from the log's start.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import polars as pl

from bbs_replay.records import Mode
from bbs_replay.runlog import RunLog

from .influence import NS, Window
from .ticks import TickWeights


@dataclass(frozen=True)
class Series:
    """A line: times (s from the log's start) and values."""

    t_s: np.ndarray
    value: np.ndarray


@dataclass(frozen=True)
class Span:
    """``[start_s, end_s)`` in which ``behavior`` held the override."""

    start_s: float
    end_s: float
    behavior: str


@dataclass(frozen=True)
class Bins:
    """The attribution averaged over time bins: ``share[j, k]`` is behavior ``j``'s mean
    weight over the ticks of bin ``k`` (``[edges_s[k], edges_s[k+1])``), ``idle[k]`` the
    fraction of its ticks that were idle (nobody's), ``ticks[k]`` how many ticks it holds."""

    behaviors: list[str]
    edges_s: np.ndarray
    share: np.ndarray
    idle: np.ndarray
    ticks: np.ndarray


def logged_output(log: RunLog, effector: str, window: Window) -> Series:
    """The live output of ``effector`` as logged, at its ticks in the window."""
    out = log.outputs.filter(pl.col("effector") == effector)
    t = out["t_ns"].to_numpy()
    sel = window.mask(t)
    return Series((t[sel] - int(log.start_ns)) / NS, out["value"].to_numpy()[sel])


def policy_output(tw: TickWeights, window: Window, start_ns: int) -> Series:
    """The outputs ``tw`` holds (the policy's re-fused outputs at the logged ticks)."""
    assert tw.value is not None
    sel = window.mask(tw.ticks)
    return Series((tw.ticks[sel] - start_ns) / NS, tw.value[sel])


def override_spans(
    t_ns: np.ndarray, winner: list[str | None], window: Window, start_ns: int
) -> list[Span]:
    """Runs of consecutive ticks in the window with the same override winner (``None``: no
    override); a span lasts to the next tick (the last one to the window's end)."""
    sel = np.flatnonzero(window.mask(t_ns))
    spans: list[Span] = []
    cur: str | None = None
    begin = 0
    for k, i in enumerate(sel):
        w = winner[int(i)]
        if w != cur:
            if cur is not None:
                spans.append(Span((int(t_ns[begin]) - start_ns) / NS,
                                  (int(t_ns[i]) - start_ns) / NS, cur))  # fmt: skip
            cur, begin = w, int(i)
        if k == len(sel) - 1 and cur is not None:
            spans.append(Span((int(t_ns[begin]) - start_ns) / NS,
                              (window.end_ns - start_ns) / NS, cur))  # fmt: skip
    return spans


def logged_overrides(log: RunLog, effector: str, window: Window) -> list[Span]:
    """The live run's override spans on ``effector``, from the logged modes and winners."""
    out = log.outputs.filter(pl.col("effector") == effector)
    over = (out["mode"] == Mode.OVERRIDE.name).to_list()
    winners = [w if o else None for w, o in zip(out["winner"].to_list(), over, strict=True)]
    return override_spans(out["t_ns"].to_numpy(), winners, window, int(log.start_ns))


def influence_bins(tw: TickWeights, window: Window, start_ns: int, bins: int = 120) -> Bins:
    """:class:`Bins` of equal width over the window (at most ``bins``, at least one tick's
    period wide). Bins without a tick have zero shares and zero idle."""
    sel = window.mask(tw.ticks)
    t = tw.ticks[sel]
    weight = tw.weight[:, sel]
    span = window.end_ns - window.start_ns
    period = int(np.median(np.diff(t))) if len(t) > 1 else span
    nbins = max(1, min(bins, span // max(period, 1)))
    edges = window.start_ns + (np.arange(nbins + 1) * span) // nbins
    k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, nbins - 1)
    ticks = np.bincount(k, minlength=nbins)
    total = np.zeros((len(tw.behaviors), nbins))
    for j in range(len(tw.behaviors)):
        total[j] = np.bincount(k, weights=weight[j], minlength=nbins)
    busy = np.bincount(k, weights=weight.sum(axis=0), minlength=nbins) if len(t) else total[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(ticks > 0, total / ticks, 0.0)
        idle = np.where(ticks > 0, 1.0 - busy / ticks, 0.0)
    return Bins(list(tw.behaviors), (edges - start_ns) / NS, share,
                np.clip(idle, 0.0, 1.0), ticks)  # fmt: skip


def decimate(s: Series, max_points: int) -> Series:
    """At most about ``max_points`` points: per bucket of consecutive points its first,
    lowest, highest and last (in time order), so spikes and steps stay visible."""
    n = len(s.t_s)
    if n <= max_points:
        return s
    buckets = max(1, max_points // 4)
    bounds = np.linspace(0, n, buckets + 1).astype(np.int64)
    keep: list[np.ndarray] = []
    for a, b in itertools.pairwise(bounds):
        if b <= a:
            continue
        seg = s.value[a:b]
        idx = {int(a), int(b - 1), int(a + np.argmin(seg)), int(a + np.argmax(seg))}
        keep.append(np.array(sorted(idx), dtype=np.int64))
    ix = np.concatenate(keep)
    return Series(s.t_s[ix], s.value[ix])
