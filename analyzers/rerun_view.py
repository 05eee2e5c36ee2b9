"""A Rerun recording of a run, with a layout (blueprint), logged by columns.

Entity paths (see ``docs/rerun.md``):

- ``map/banks``, ``map/buoys``, ``map/rocks``, ``map/dock`` (static); ``map/boat`` (pose over
  time), ``map/boat/heading`` (arrow), ``map/track`` (the whole path, static),
  ``map/movers`` (moving craft over time), ``map/buoys_passed`` (passed buoys over time);
- ``effectors/<e>/output`` (the live fused output), ``effectors/<e>/replay/<policy>`` (a
  re-fused output), ``effectors/<e>/votes/<behavior>`` (each vote's value at its arrival),
  ``effectors/<e>/priority/<behavior>``, ``effectors/<e>/mode`` (1 fused, 2 override,
  3 fallback, 4 idle) and ``effectors/<e>/override`` (1 while an override holds);
- ``behaviors/events`` (text log: on/off, faults, refused votes), ``behaviors/<b>/enabled``;
- ``sensors/<s>/<field>`` for each numeric scalar field.

Everything over time goes through ``send_columns`` (one call per entity), never a log call
per point: a million points take about a second.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import rerun as rr
import rerun.blueprint as rrb

from bbs_replay.logcut import Selection, cut
from bbs_replay.records import Mode
from bbs_replay.replay import Replayed, prepare, replay_log
from bbs_replay.runlog import RunLog

TIMELINE = "time"
_COLORS = {
    "red": (230, 60, 50),
    "green": (40, 170, 70),
    "yellow": (240, 200, 40),
    "blue": (50, 110, 230),
    "orange": (245, 140, 30),
    "white": (235, 235, 235),
}
_PALETTE = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
]
_MODE_LEVEL = {"fault": "ERROR", "refused_vote": "WARN", "disabled": "WARN", "restarted": "WARN"}


def _time(log: RunLog, t_ns: np.ndarray) -> rr.TimeColumn:
    if log.config.clock == "wall":
        return rr.TimeColumn(TIMELINE, timestamp=np.asarray(t_ns).astype("datetime64[ns]"))
    return rr.TimeColumn(TIMELINE, duration=np.asarray(t_ns).astype("timedelta64[ns]"))


def _set_time(rec: rr.RecordingStream, log: RunLog, t_ns: int) -> None:
    if log.config.clock == "wall":
        rec.set_time(TIMELINE, timestamp=np.datetime64(int(t_ns), "ns"))
    else:
        rec.set_time(TIMELINE, duration=np.timedelta64(int(t_ns), "ns"))


def blueprint(log: RunLog, policies: Sequence[str] = ()) -> rrb.Blueprint:
    """The layout: the canal map across the top, one plot per effector below it (votes,
    live and replayed output), then the fusion modes, priorities, behaviors on/off, events
    and sensors in tabs. (Blueprint queries take no ``*`` inside a path in Rerun 0.41, so
    the contents name each effector and behavior.)"""
    effectors = log.config.effector_names()
    plots: list[Any] = []
    for e in effectors:
        plots.append(
            rrb.TimeSeriesView(
                name=f"{e}: votes and fused output",
                origin=f"/effectors/{e}",
                contents=["$origin/output", "$origin/winner/**", "$origin/votes/**",
                          "$origin/replay/**"],
            )
        )
    tabs: list[Any] = [
        rrb.TimeSeriesView(
            name="fusion mode",
            origin="/effectors",
            contents=[f"$origin/{e}/{k}" for e in effectors for k in ("mode", "override")],
        ),
        rrb.TimeSeriesView(
            name="priorities",
            origin="/effectors",
            contents=[f"$origin/{e}/priority/**" for e in effectors],
        ),
        rrb.TimeSeriesView(
            name="behaviors on/off",
            origin="/behaviors",
            contents=[f"$origin/{b}/enabled" for b in _switches(log)],
        ),
        rrb.TextLogView(name="events", origin="/behaviors/events"),
        rrb.TimeSeriesView(name="sensors", origin="/sensors"),
    ]
    rows: list[Any] = []
    if has_map(log):  # the canal is long and narrow: a full-width strip on top
        rows.append(rrb.Spatial2DView(name="canal", origin="/map"))
    shares = [1.0] if has_map(log) else []
    if plots:  # a log from elsewhere may have no effector
        rows.append(rrb.Horizontal(*plots) if len(plots) > 1 else plots[0])
        shares.append(2.0)
    rows.append(rrb.Tabs(*tabs))
    shares.append(1.5)
    return rrb.Blueprint(
        rrb.Vertical(*rows, row_shares=shares),
        collapse_panels=True,
    )


def write_rrd(
    log: RunLog,
    path: str | Path,
    *,
    policies: Sequence[str] = (),
    spawn: bool = False,
    application_id: str = "bbs-replay",
    window: tuple[int | None, int | None] = (None, None),
) -> list[str]:
    """Write ``log`` as a Rerun recording at ``path`` (and open a viewer with ``spawn``).
    ``policies`` adds each one's re-fused output beside the live one. ``window`` (absolute
    log times ``[start, end)``) keeps only that part of the run; the re-fused outputs are
    those of the whole log, as ``bbs replay --start/--end`` compares them. Returns the
    entity paths written."""
    replays: dict[str, dict[str, Replayed]] = {}
    if policies:
        prepared = prepare(log)
        replays = {p: replay_log(log, p, prepared=prepared) for p in policies}
    if window != (None, None):
        replays = {
            p: {e: r.window(*window) for e, r in reps.items()} for p, reps in replays.items()
        }
        log = cut(log, Selection(*window), carry=False).log
    rec = rr.RecordingStream(application_id, recording_id=None, send_properties=True)
    # only the run's own timeline: no wall-clock log_time / log_tick beside it
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    bp = blueprint(log, policies)
    memory = None
    if spawn:
        rec.save(str(path), default_blueprint=bp)
        rec.spawn(default_blueprint=bp, connect=False)
    else:
        # recorded in memory and written here, so that a full disk is an OSError naming the
        # file (Rerun's own file writer thread can block on it, or fail in the background)
        memory = rec.memory_recording()
        rec.send_blueprint(bp, make_active=True, make_default=True)
    paths: list[str] = []
    _map(rec, log, paths)
    _effectors(rec, log, replays, paths)
    _behaviors(rec, log, paths)
    _sensors(rec, log, paths)
    rec.flush()
    if memory is not None:
        data = memory.drain_as_bytes()
        with open(path, "wb") as f:
            f.write(data)
    rec.disconnect()
    return paths


def _send(
    rec: rr.RecordingStream, log: RunLog, entity: str, t: np.ndarray, cols: Any, paths: list[str]
) -> None:
    if len(t):
        rec.send_columns(entity, indexes=[_time(log, t)], columns=cols)
        paths.append(entity)


def _map(rec: rr.RecordingStream, log: RunLog, paths: list[str]) -> None:
    g = log.geometry
    if g is not None:
        banks = [np.asarray(b, dtype=np.float64) for b in g.get("banks", [])]
        if banks:
            rec.log(
                "map/banks", rr.LineStrips2D(banks, colors=[(120, 90, 60)], radii=0.3), static=True
            )
            paths.append("map/banks")
        buoys = g.get("buoys", [])
        if buoys:
            rec.log(
                "map/buoys",
                rr.Points2D(
                    [[b["x"], b["y"]] for b in buoys],
                    radii=[b.get("radius", 0.5) for b in buoys],
                    colors=[_COLORS.get(str(b.get("color")), (200, 200, 200)) for b in buoys],
                    labels=[str(i + 1) for i in range(len(buoys))],
                    show_labels=True,
                ),
                static=True,
            )
            paths.append("map/buoys")
        rocks = [o for o in g.get("obstacles", []) if not o.get("moving")]
        if rocks:
            rec.log(
                "map/rocks",
                rr.Points2D(
                    [[o["x"], o["y"]] for o in rocks],
                    radii=[o["radius"] for o in rocks],
                    colors=[(110, 110, 110)],
                    labels=[o.get("name", "") for o in rocks],
                ),
                static=True,
            )
            paths.append("map/rocks")
        dock = g.get("dock")
        if dock:
            r = float(dock.get("radius", 1.0))
            rec.log(
                "map/dock",
                rr.Boxes2D(
                    centers=[[dock["x"], dock["y"]]],
                    half_sizes=[[r, r]],
                    colors=[(90, 60, 200)],
                    labels=["dock"],
                ),
                static=True,
            )
            paths.append("map/dock")
    boat = log.boat
    if boat is not None and boat.height:
        t = boat["t_ns"].to_numpy()
        xy = np.column_stack([boat["x"].to_numpy(), boat["y"].to_numpy()])
        h = boat["heading"].to_numpy()
        rec.log("map/track", rr.LineStrips2D([xy], colors=[(30, 144, 255)], radii=0.1), static=True)
        paths.append("map/track")
        _send(
            rec,
            log,
            "map/boat",
            t,
            rr.Points2D.columns(
                positions=xy,
                radii=np.full(len(t), 0.8, np.float32),
                colors=np.tile(np.array([[20, 20, 160, 255]], np.uint8), (len(t), 1)),
            ),
            paths,
        )
        vec = np.column_stack([np.cos(h), np.sin(h)]) * 3.0
        _send(rec, log, "map/boat/heading", t, rr.Arrows2D.columns(origins=xy, vectors=vec), paths)
        if "buoys_passed" in boat.columns and g is not None and g.get("buoys"):
            _buoys_passed(rec, log, boat, g["buoys"], paths)
    movers = log.movers
    if movers is not None and movers.height:
        per_t = movers.group_by("t_ns", maintain_order=True).len().sort("t_ns")
        m = movers.sort("t_ns", maintain_order=True)
        _send(
            rec,
            log,
            "map/movers",
            per_t["t_ns"].to_numpy(),
            rr.Points2D.columns(
                positions=np.column_stack([m["x"].to_numpy(), m["y"].to_numpy()]),
                radii=m["radius"].to_numpy().astype(np.float32),
                colors=np.tile(np.array([[200, 90, 20, 255]], np.uint8), (m.height, 1)),
            ).partition(per_t["len"].to_numpy()),
            paths,
        )


def _buoys_passed(
    rec: rr.RecordingStream,
    log: RunLog,
    boat: pl.DataFrame,
    buoys: list[dict[str, Any]],
    paths: list[str],
) -> None:
    """The passed buoys, ringed in green, from the moment each is passed (a few events)."""
    passed = boat["buoys_passed"].to_numpy()
    t = boat["t_ns"].to_numpy()
    change = np.flatnonzero(np.diff(passed, prepend=0) > 0)
    for i in change.tolist():
        k = int(passed[i])
        _set_time(rec, log, int(t[i]))
        rec.log(
            "map/buoys_passed",
            rr.Points2D(
                [[b["x"], b["y"]] for b in buoys[:k]],
                radii=[float(b.get("radius", 0.5)) * 1.8 for b in buoys[:k]],
                colors=[(40, 220, 90, 120)],
            ),
        )
    if change.size:
        paths.append("map/buoys_passed")
    rec.reset_time()


def _effectors(
    rec: rr.RecordingStream,
    log: RunLog,
    replays: dict[str, dict[str, Replayed]],
    paths: list[str],
) -> None:
    outputs = {k[0]: df for k, df in log.outputs.partition_by("effector", as_dict=True).items()}
    votes = dict(log.votes.partition_by(["effector", "behavior"], as_dict=True).items())
    behaviors = sorted({b for (_, b) in votes})
    color = {b: _PALETTE[i % len(_PALETTE)] for i, b in enumerate(behaviors)}
    mode_code = {m.name: int(m) for m in Mode}
    for e in log.config.effector_names():
        base = f"effectors/{e}"
        out = outputs.get(e)
        if out is not None and out.height:
            t = out["t_ns"].to_numpy()
            white = rr.SeriesLines(names="live output", colors=[(250, 250, 250)], widths=2.5)
            _series(rec, log, f"{base}/output", t, out["value"].to_numpy(), white, paths)
            modes = out["mode"].replace_strict(mode_code, default=0, return_dtype=pl.Int64)
            codes = modes.to_numpy().astype(np.float64)
            style = rr.SeriesLines(names=f"{e} mode")
            _series(rec, log, f"{base}/mode", t, codes, style, paths)
            over = (codes == float(Mode.OVERRIDE)).astype(np.float64)
            style = rr.SeriesLines(names=f"{e} override", colors=[(220, 30, 30)])
            _series(rec, log, f"{base}/override", t, over, style, paths)
            _winners(rec, log, base, out, color, paths)
        for p, reps in replays.items():
            rep = reps.get(e)
            if rep is not None and len(rep.value):
                style = rr.SeriesLines(names=f"replay: {p}", widths=1.5)
                _series(rec, log, f"{base}/replay/{p}", rep.t_ns, rep.value, style, paths)
        for b in behaviors:
            df = votes.get((e, b))
            if df is None or not df.height:
                continue
            t = df["arrival_ns"].to_numpy()
            for sub, col, label in (("votes", "value", b), ("priority", "priority", f"{e}/{b}")):
                dots = rr.SeriesPoints(names=label, colors=[color[b]], marker_sizes=2.0)
                _series(rec, log, f"{base}/{sub}/{b}", t, df[col].to_numpy(), dots, paths)


def _winners(
    rec: rr.RecordingStream,
    log: RunLog,
    base: str,
    out: pl.DataFrame,
    color: dict[str, tuple[int, int, int]],
    paths: list[str],
) -> None:
    """The ticks a behavior decided alone (override, or a policy naming a winner) as wide
    translucent points over the output line, one series per winner named after it: the
    override spans are shaded in the winner's colour and labelled with its name."""
    won = out.filter(pl.col("winner").is_not_null() & (pl.col("winner") != ""))
    for (b,), df in sorted(won.partition_by("winner", as_dict=True).items()):
        rgb = color.get(str(b), (220, 30, 30))
        label = f"{b} decides alone" if df["mode"][0] != "OVERRIDE" else f"override: {b}"
        dots = rr.SeriesPoints(names=label, colors=[(*rgb, 110)], marker_sizes=7.0)
        t = df["t_ns"].to_numpy()
        _series(rec, log, f"{base}/winner/{b}", t, df["value"].to_numpy(), dots, paths)


def _series(
    rec: rr.RecordingStream,
    log: RunLog,
    entity: str,
    t: np.ndarray,
    values: np.ndarray,
    style: Any,
    paths: list[str],
) -> None:
    """A time series: its style (static) and its scalars by columns."""
    rec.log(entity, style, static=True)
    _send(rec, log, entity, t, rr.Scalars.columns(scalars=values), paths)


def _behaviors(rec: rr.RecordingStream, log: RunLog, paths: list[str]) -> None:
    ev = log.events
    if ev.height:
        text = [
            f"{c}: {k}" + (f" ({d})" if d else "")
            for c, k, d in zip(ev["component"], ev["kind"], ev["detail"], strict=True)
        ]
        level = [_MODE_LEVEL.get(k, "INFO") for k in ev["kind"]]
        _send(
            rec,
            log,
            "behaviors/events",
            ev["t_ns"].to_numpy(),
            rr.TextLog.columns(text=text, level=level),
            paths,
        )
    for b, (t, on) in _switches(log).items():
        _send(rec, log, f"behaviors/{b}/enabled", t, rr.Scalars.columns(scalars=on), paths)


def _switches(log: RunLog) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per behavior that was ever off: times and 1/0 of being on, from its start state and
    its enabled/disabled events."""
    ev = log.events.filter(pl.col("kind").is_in(["enabled", "disabled"]))
    out = {}
    for b, comp in log.config.behaviors.items():
        mine = ev.filter(pl.col("component") == b)
        first = 1.0 if comp.enabled else 0.0
        if mine.height or first == 0.0:
            t = np.concatenate([[log.config.start_ns], mine["t_ns"].to_numpy()]).astype(np.int64)
            on = np.concatenate([[first], (mine["kind"] == "enabled").to_numpy().astype(float)])
            out[b] = (t, on)
    return out


def _sensors(rec: rr.RecordingStream, log: RunLog, paths: list[str]) -> None:
    for s, df in sorted(log.readings.items()):
        if not df.height or "t_ns" not in df.columns:
            continue
        t = df["t_ns"].to_numpy()
        for col, dtype in df.schema.items():
            if col == "t_ns" or not dtype.is_numeric():
                continue
            x = df[col].cast(pl.Float64).to_numpy()
            if np.all(np.isnan(x)):
                continue
            _send(rec, log, f"sensors/{s}/{col}", t, rr.Scalars.columns(scalars=x), paths)


def has_map(log: RunLog) -> bool:
    """Whether the log holds a world to draw (static geometry or the boat's track)."""
    return log.geometry is not None or (log.boat is not None and log.boat.height > 0)


def describe_layout(log: RunLog | None = None) -> str:
    """One paragraph for the command's output, for this ``log``'s layout."""
    tail = (
        "per effector the votes (points) and the fused output (line); bottom: tabs for "
        "fusion mode, priorities, behaviors on/off, events and sensors"
    )
    if log is not None and not has_map(log):
        return f"no map (the log holds no world ground truth); top: {tail}"
    return (
        "top: the canal map (banks, buoys, rocks, dock, the boat's track and pose); "
        f"middle: {tail}"
    )


__all__ = ["TIMELINE", "blueprint", "describe_layout", "has_map", "write_rrd"]
