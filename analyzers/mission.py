"""Mission metrics from the log, and legs (between buoys passed) with who was in control.

Where the legs come from, in order:

1. a ``buoys_passed`` column in ``log.boat`` (world snapshots), when the reader gives one:
   a leg ends at each snapshot where the count goes up;
2. else the boat track (``log.boat``: x, y) against the buoys, with the simulation's own
   rule (buoy ``j >= next`` within ``pass_distance_m`` of the boat is passed, in course order):
   buoys and ``pass_distance_m`` from the world geometry in the log or from the scenario text
   in ``bbs.run``; the pass times are then those of the snapshots (``snapshot_hz``), so up to
   one snapshot period late;
3. else the log holds no leg information, and the report says so.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bbs_replay.runlog import RunLog

from .influence import NS, EffectorInfluence, Window, log_window

LEG_KEYS = ("leg", "label", "start_s", "end_s", "ticks", "effector", "leader", "leader_share",
            "shares")  # fmt: skip


@dataclass(frozen=True)
class Leg:
    index: int
    label: str
    start_ns: int
    end_ns: int


def mission(log: RunLog) -> dict[str, Any] | None:
    """The mission metrics the log holds (``bbs.summary``), or None."""
    return dict(log.mission) if log.mission else None


def _buoys_and_pass_distance(log: RunLog) -> tuple[list[tuple[float, float]], float] | None:
    geometry = getattr(log, "geometry", None) or {}
    buoys = [(float(b["x"]), float(b["y"])) for b in geometry.get("buoys", []) if "x" in b]
    pass_m: float | None = None
    try:
        sc = tomllib.loads(log.config.scenario) if log.config.scenario else {}
    except tomllib.TOMLDecodeError:
        sc = {}
    world = sc.get("world", {}) if isinstance(sc, dict) else {}
    if isinstance(world, Mapping):
        if not buoys:
            buoys = [(float(b["x"]), float(b["y"])) for b in world.get("buoys", [])
                     if isinstance(b, Mapping) and "x" in b and "y" in b]  # fmt: skip
        if isinstance(world.get("pass_distance_m"), int | float):
            pass_m = float(world["pass_distance_m"])
    if not buoys or pass_m is None:
        return None
    return buoys, pass_m


def pass_times(log: RunLog) -> tuple[list[tuple[int, int]], str]:
    """``[(t_ns, buoy index)]`` of each buoy passed, and where they came from (a note)."""
    boat = getattr(log, "boat", None)
    if boat is not None and boat.height and "buoys_passed" in boat.columns:
        t = boat["t_ns"].to_numpy()
        c = boat["buoys_passed"].to_numpy()
        prev = np.concatenate(([0], c[:-1]))
        out = [(int(ti), int(ci) - 1) for ti, ci, pi in zip(t, c, prev, strict=True) if ci > pi]
        return out, "buoys_passed in the world snapshots"
    geo = _buoys_and_pass_distance(log)
    if boat is None or not boat.height or geo is None or not {"x", "y"} <= set(boat.columns):
        return [], "the log holds no leg information (no buoys_passed, no boat track with buoys)"
    buoys, pass_m = geo
    t = boat["t_ns"].to_list()
    xs, ys = boat["x"].to_list(), boat["y"].to_list()
    d2 = pass_m * pass_m
    nxt = 0
    out = []
    for ti, x, y in zip(t, xs, ys, strict=True):
        for j in range(nxt, len(buoys)):
            bx, by = buoys[j]
            if (x - bx) ** 2 + (y - by) ** 2 <= d2:
                out.append((int(ti), j))
                nxt = j + 1
                break
    return out, (f"derived from the boat track and the buoys (pass distance {pass_m:g} m); "
                 "pass times are snapshot times")  # fmt: skip


def legs(log: RunLog, window: Window) -> tuple[list[Leg], str]:
    """The legs of the run (log start -> buoy 1 -> ... -> log end) that overlap ``window``,
    clipped to it, and where the pass times came from."""
    passes, note = pass_times(log)
    whole = log_window(log)
    edges = [whole.start_ns] + [t for t, _ in passes] + [whole.end_ns]
    labels = ["start"] + [f"buoy {j + 1}" for _, j in passes] + ["end"]
    if not passes and "no leg information" in note:
        return [], note
    out = []
    for k in range(len(edges) - 1):
        s, e = max(edges[k], window.start_ns), min(edges[k + 1], window.end_ns)
        if e > s:
            out.append(Leg(k, f"{labels[k]} -> {labels[k + 1]}", s, e))
    return out, note


def leg_rows(
    results: Mapping[str, EffectorInfluence], leg_list: Sequence[Leg], start_ns: int
) -> list[dict[str, Any]]:
    """Per leg and effector: the behavior with the highest weight share (who was in control),
    and every behavior's share over the leg's ticks."""
    rows = []
    for leg in leg_list:
        w = Window(leg.start_ns, leg.end_ns)
        for eff, ei in results.items():
            tw = ei.tw
            sel = w.mask(tw.ticks)
            n = int(sel.sum())
            shares = tw.weight[:, sel].mean(axis=1) if n else np.zeros(len(tw.behaviors))
            top = int(np.argmax(shares)) if len(shares) and shares.max() > 0 else -1
            rows.append({
                "leg": leg.index,
                "label": leg.label,
                "start_s": (leg.start_ns - start_ns) / NS,
                "end_s": (leg.end_ns - start_ns) / NS,
                "ticks": n,
                "effector": eff,
                "leader": tw.behaviors[top] if top >= 0 else None,
                "leader_share": float(shares[top]) if top >= 0 else 0.0,
                "shares": {b: float(s) for b, s in zip(tw.behaviors, shares, strict=True)},
            })  # fmt: skip
    return rows
