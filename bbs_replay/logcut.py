"""Part of a run log: a time window and a choice of behaviors, effectors and topics.

``bbs cat`` prints the records a :class:`Selection` keeps (:func:`iter_records`);
``bbs filter`` writes them as a log of their own (:func:`cut`), adding the votes that
arrived before the window and may still be live in it, so that replaying the cut gives the
same outputs as replaying the whole log and keeping the window (docs/log-format.md,
"Filtered logs"). Times are the log's own: a cut is not shifted to start at zero.

The topics a run log stands for are those of the log format (design §3):
``/bbs/votes/<effector>/<behavior>``, ``/bbs/effectors/<effector>``, ``/bbs/sensors/<sensor>``,
``/bbs/events`` and the world ground truth ``/world/...`` (the canal's ``/world/state``, from
which the recorder also writes ``/world/boat``, ``/world/tf``, ``/world/scene`` and, at
start, ``/world/static``: they go together).
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import heapq
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import polars as pl

from .errors import ConfigError
from .runlog import RunLog
from .worlds import DEFAULT_WORLD, get_world

VOTES_PREFIX = "/bbs/votes/"
OUTPUTS_PREFIX = "/bbs/effectors/"
SENSORS_PREFIX = "/bbs/sensors/"
EVENTS_TOPIC = "/bbs/events"
#: the world's topics (those of the canal's codec)
WORLD_TOPICS = tuple(get_world(DEFAULT_WORLD).topics)

#: the rule by which a cut keeps votes from before its window (also in its metadata)
CARRY_RULE = (
    "votes that arrived before the window and may still count in it: on each effector, "
    "each behavior's latest vote (the one in its slot), and every vote with "
    "arrival_ns + lifetime_ns > start_ns"
)


@dataclass(frozen=True)
class Selection:
    """What to keep of a log. Times are absolute log times (ns), the window is
    ``[start_ns, end_ns)``; an empty ``behaviors``/``effectors``/``topics`` keeps all.
    ``topics`` are shell-style globs (``/bbs/votes/speed/*``)."""

    start_ns: int | None = None
    end_ns: int | None = None
    behaviors: tuple[str, ...] = ()
    effectors: tuple[str, ...] = ()
    topics: tuple[str, ...] = ()

    def is_everything(self) -> bool:
        return self == Selection()

    def in_window(self, col: str) -> pl.Expr:
        e = pl.lit(True)
        if self.start_ns is not None:
            e &= pl.col(col) >= self.start_ns
        if self.end_ns is not None:
            e &= pl.col(col) < self.end_ns
        return e

    def topic_ok(self, topic: str) -> bool:
        return not self.topics or any(fnmatch.fnmatchcase(topic, g) for g in self.topics)

    def world_ok(self) -> bool:
        return any(self.topic_ok(t) for t in WORLD_TOPICS)


def log_topics(log: RunLog) -> list[str]:
    """The topics whose records ``log`` holds, sorted."""
    pairs = log.votes.select("effector", "behavior").unique().rows()
    topics = {f"{VOTES_PREFIX}{e}/{b}" for e, b in pairs}
    topics |= {f"{OUTPUTS_PREFIX}{e}" for e in log.outputs["effector"].unique().to_list()}
    topics |= {f"{SENSORS_PREFIX}{s}" for s, df in log.readings.items() if df.height}
    if log.events.height:
        topics.add(EVENTS_TOPIC)
    if any(df.height for df in log.world.values()):
        topics.update(WORLD_TOPICS)
    return sorted(topics)


def _unknown(kind: str, names: Iterable[str], known: Sequence[str]) -> None:
    for n in names:
        if n not in known:
            close = difflib.get_close_matches(n, known, n=2)
            hint = f"; did you mean {' or '.join(map(repr, close))}?" if close else ""
            raise ConfigError(
                f"the log has no {kind} {n!r} (it has: {', '.join(known) or 'none'}){hint}"
            )


def check(log: RunLog, sel: Selection) -> None:
    """Refuse a selection naming what the log lacks, or an empty window."""
    behaviors = sorted(set(log.config.behavior_names()) | set(log.votes["behavior"].unique()))
    _unknown("behavior", sel.behaviors, behaviors)
    _unknown("effector", sel.effectors, log.config.effector_names())
    topics = log_topics(log)
    for g in sel.topics:
        if not any(fnmatch.fnmatchcase(t, g) for t in topics):
            raise ConfigError(f"topic {g!r} matches no topic of the log (it has: "
                              f"{', '.join(topics)})")  # fmt: skip
    if sel.start_ns is not None and sel.end_ns is not None and sel.end_ns <= sel.start_ns:
        raise ConfigError("the window is empty: its end must be after its start")


def _votes(log: RunLog, sel: Selection, carry: bool) -> tuple[pl.DataFrame, int]:
    v = log.votes
    keep = pl.lit(True)
    if sel.behaviors:
        keep &= pl.col("behavior").is_in(list(sel.behaviors))
    if sel.effectors:
        keep &= pl.col("effector").is_in(list(sel.effectors))
    if sel.topics:
        topic = pl.concat_str(pl.lit(VOTES_PREFIX), "effector", pl.lit("/"), "behavior")
        ok = [f"{VOTES_PREFIX}{e}/{b}" for e, b in v.select("effector", "behavior").unique().rows()
              if sel.topic_ok(f"{VOTES_PREFIX}{e}/{b}")]  # fmt: skip
        keep &= topic.is_in(ok)
    v = v.filter(keep)
    inside = v.filter(sel.in_window("arrival_ns"))
    a = sel.start_ns
    if not carry or a is None:
        return inside, 0
    before = v.filter(pl.col("arrival_ns") < a).with_row_index("_row")
    latest = before.group_by("effector", "behavior").agg(pl.col("_row").max())["_row"]
    carried = before.filter(
        pl.col("_row").is_in(latest.implode()) | (pl.col("arrival_ns") + pl.col("lifetime_ns") > a)
    ).drop("_row")
    return pl.concat([carried, inside]), carried.height


@dataclass
class Cut:
    """A selection of a log as a log of its own: ``log`` (its agent without the dropped
    behaviors and effectors), how many votes were ``carried`` in from before the window,
    and the components dropped."""

    log: RunLog
    carried: int
    dropped: list[str]
    world: bool


def cut(log: RunLog, sel: Selection, *, carry: bool = True) -> Cut:
    """Keep what ``sel`` selects of ``log``; with ``carry`` also the votes from before the
    window that may count in it (:data:`CARRY_RULE`). Behaviors and effectors left out
    by ``sel`` are dropped from the agent, so the cut describes what it holds; sensors stay
    (their readings may simply be left out by ``topics``)."""
    check(log, sel)
    votes, carried = _votes(log, sel, carry)
    outputs = log.outputs.filter(sel.in_window("t_ns"))
    if sel.effectors:
        outputs = outputs.filter(pl.col("effector").is_in(list(sel.effectors)))
    if sel.topics:
        names = [e for e in outputs["effector"].unique().to_list()
                 if sel.topic_ok(OUTPUTS_PREFIX + e)]  # fmt: skip
        outputs = outputs.filter(pl.col("effector").is_in(names))
    cfg = log.config
    dropped = [b for b in cfg.behavior_names() if sel.behaviors and b not in sel.behaviors]
    dropped += [e for e in cfg.effector_names() if sel.effectors and e not in sel.effectors]
    events = log.events.filter(sel.in_window("t_ns"))
    if dropped:
        events = events.filter(~pl.col("component").is_in(dropped))
    if not sel.topic_ok(EVENTS_TOPIC):
        events = events.clear()
    readings = {
        s: df.filter(sel.in_window("t_ns"))
        for s, df in log.readings.items()
        if sel.topic_ok(SENSORS_PREFIX + s)
    }
    world = sel.world_ok()
    agent = dict(cfg.agent)
    if dropped:
        agent["components"] = [c for c in agent.get("components", []) if c.get("name") not in
                               dropped]  # fmt: skip
    config = dataclasses.replace(cfg, agent=agent, specs=()) if dropped else cfg
    out = RunLog(
        config=config,
        votes=votes,
        outputs=outputs,
        events=events,
        readings=readings,
        geometry=log.geometry if world else None,
        mission=log.mission,
        recovered=log.recovered,
        recovery_note=log.recovery_note,
        path=log.path,
        world={
            name: df.filter(sel.in_window("t_ns"))
            for name, df in log.world.items()
            if world and "t_ns" in df.columns
        },
    )
    return Cut(out, carried, dropped, world)


# --------------------------------------------------------------------------- records


def _stream(df: pl.DataFrame, time_col: str, extra: Mapping[str, Any], topic: Any) -> Iterator[
        dict[str, Any]]:  # fmt: skip
    for row in df.iter_rows(named=True):
        t = row.pop(time_col)
        rec: dict[str, Any] = {"t_ns": t, "topic": topic(row), **extra}
        rec.update(row)
        yield rec


def iter_records(log: RunLog) -> Iterator[dict[str, Any]]:
    """Every record of ``log`` as a dict, in time order (at equal times: votes, outputs,
    events, readings, world), with ``t_ns``, ``topic`` and ``type`` (``vote``, ``output``,
    ``event``, ``reading``, ``world``) first. Keys: docs/json-outputs.md (``bbs cat``)."""
    streams: list[Iterator[dict[str, Any]]] = [
        _stream(log.votes.select("arrival_ns", "effector", "behavior", "value", "priority",
                                 "lifetime_ns", "seq", "cast_ns"),
                "arrival_ns", {"type": "vote"},
                lambda r: f"{VOTES_PREFIX}{r['effector']}/{r['behavior']}"),
        _stream(log.outputs, "t_ns", {"type": "output"}, lambda r: OUTPUTS_PREFIX + r["effector"]),
        _stream(log.events, "t_ns", {"type": "event"}, lambda r: EVENTS_TOPIC),
    ]  # fmt: skip
    for s, df in sorted(log.readings.items()):
        if "t_ns" in df.columns and df.height:
            streams.append(_readings(s, df))
    if log.boat is not None and log.boat.height:
        streams.append(_world(log))
    yield from heapq.merge(*streams, key=lambda r: r["t_ns"])


def _readings(sensor: str, df: pl.DataFrame) -> Iterator[dict[str, Any]]:
    topic = SENSORS_PREFIX + sensor
    for row in df.sort("t_ns", maintain_order=True).iter_rows(named=True):
        t = row.pop("t_ns")
        yield {"t_ns": t, "topic": topic, "type": "reading", "sensor": sensor, "data": row}


def _world(log: RunLog) -> Iterator[dict[str, Any]]:
    assert log.boat is not None
    movers: dict[int, list[dict[str, Any]]] = {}
    if log.movers is not None:
        for m in log.movers.iter_rows(named=True):
            movers.setdefault(m.pop("t_ns"), []).append(m)
    for row in log.boat.sort("t_ns", maintain_order=True).iter_rows(named=True):
        t = row.pop("t_ns")
        row["movers"] = movers.get(t, [])
        yield {"t_ns": t, "topic": WORLD_TOPICS[0], "type": "world", "data": row}


def world_snapshots(log: RunLog) -> Iterator[tuple[int, dict[str, Any]]]:
    """The canal world's tables of ``log`` (``boat``, ``movers``) back as the snapshots the
    world gives its sinks (``{"boat": {...}, "buoys_passed": n, "movers": [...]}``), in time
    order, for recording them again. (World codecs turn snapshots into tables but not
    back; a world with other tables would need that inverse.)"""
    for rec in _world(log) if log.boat is not None else iter(()):
        d = rec["data"]
        boat = {k: d[k] for k in ("x", "y", "heading", "speed", "yaw_rate") if k in d}
        snap: dict[str, Any] = {"boat": boat, "movers": d["movers"]}
        if d.get("buoys_passed") is not None:
            snap["buoys_passed"] = d["buoys_passed"]
        yield rec["t_ns"], snap
