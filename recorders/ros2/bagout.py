"""``bbs export``: re-fused effector outputs as a ROS 2 bag of ``geometry_msgs/Twist``.

The caller (the command line) replays the log and hands over each effector's published
rows; this module writes them as Twist messages on one topic, and, for a log that
``bbs import`` made, the inputs and locks back on their own topics, so that the bag
replays in ROS (``ros2 bag play``) and imports again with the same twist_mux config.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bbs_replay.runlog import RunLog

from .bagin import BOOL, FIELDS, TWIST
from .errors import BagError

STORAGES = ("mcap", "sqlite3")


@dataclass
class ExportReport:
    """What ``export_bag`` wrote: messages per topic."""

    path: str
    topic: str
    outputs: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def twist_rows(
    published: Mapping[str, tuple[np.ndarray, np.ndarray]], fields: Mapping[str, str]
) -> tuple[np.ndarray, np.ndarray]:
    """Times and a (messages x 6) array of Twist components from each mapped effector's
    published ``(t_ns, value)`` rows. Effectors with the same tick rows (those of one
    imported mux) are zipped row by row; otherwise each message is at a distinct tick time of
    any of them, every component holding its effector's latest value (0 before the first)."""
    mapped = {f: published[e] for f, e in fields.items() if e in published}
    if not mapped:
        return np.zeros(0, np.int64), np.zeros((0, 6))
    series = list(mapped.values())
    first_t = series[0][0]
    same = all(len(t) == len(first_t) and np.array_equal(t, first_t) for t, _ in series)
    times = first_t if same else np.unique(np.concatenate([t for t, _ in series]))
    out = np.zeros((len(times), 6))
    for f, (t, v) in mapped.items():
        k = FIELDS.index(f)
        if same:
            out[:, k] = v
        else:
            j = np.searchsorted(t, times, side="right") - 1
            out[:, k] = np.where(j >= 0, v[np.maximum(j, 0)], 0.0)
    return np.asarray(times, dtype=np.int64), out


def export_bag(
    path: str | Path,
    published: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    topic: str,
    fields: Mapping[str, str],
    log: RunLog | None = None,
    with_inputs: bool = True,
    storage: str = "mcap",
) -> ExportReport:
    """Write a rosbag2 bag at ``path`` (a new directory): the Twist messages made from
    ``published`` (effector -> published ``(t_ns, value)`` rows; ``fields`` maps Twist
    fields such as ``linear_x`` to effectors) on ``topic``, and with ``with_inputs`` the
    inputs and locks of a ``bbs import`` log as they were."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    out = Path(path)
    if storage not in STORAGES:
        raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
    if out.exists():
        raise BagError(f"{out} exists already (a bag is a new directory)")
    if not out.parent.is_dir():
        raise BagError(f"{out}: no such directory {str(out.parent)!r}")
    for f in fields:
        if f not in FIELDS:
            raise BagError(f"{f!r} is not a Twist field (one of {', '.join(FIELDS)})")
    ts = get_typestore(Stores.LATEST)
    rep = ExportReport(str(out), topic)
    times, rows = twist_rows(published, fields)
    streams: list[tuple[str, str, list[tuple[int, Any]]]] = [
        (topic, TWIST, [(int(t), _twist(ts, r)) for t, r in zip(times.tolist(), rows,
                                                                strict=True)])
    ]  # fmt: skip
    rep.outputs = len(times)
    if with_inputs and log is not None:
        streams += _log_inputs(log, ts, topic, rep)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    try:
        with Writer(out, version=9, storage_plugin=plugin) as w:
            conns = {}
            for name, msgtype, _ in streams:
                conns[name] = w.add_connection(name, msgtype, typestore=ts)
            merged = sorted(
                ((t, k, i, msg) for k, (_, _, msgs) in enumerate(streams)
                 for i, (t, msg) in enumerate(msgs)),
                key=lambda x: (x[0], x[1], x[2]),
            )  # fmt: skip
            for t, k, _, msg in merged:
                name, msgtype, _ = streams[k]
                w.write(conns[name], t, ts.serialize_cdr(msg, msgtype))
    except BagError:
        raise
    except Exception as err:
        raise BagError(f"{out}: cannot write the bag: {err}") from err
    rep.topics = {name: len(msgs) for name, _, msgs in streams}
    return rep


def _twist(ts: Any, r: np.ndarray) -> Any:
    vec = ts.types["geometry_msgs/msg/Vector3"]
    tw = ts.types[TWIST]
    x = [float(v) for v in r]
    return tw(linear=vec(x=x[0], y=x[1], z=x[2]), angular=vec(x=x[3], y=x[4], z=x[5]))


def _log_inputs(
    log: RunLog, ts: Any, out_topic: str, rep: ExportReport
) -> list[tuple[str, str, list[tuple[int, Any]]]]:
    """The inputs and locks of a ``bbs import`` log, back as Twist and Bool messages."""
    ros2 = log.config.agent.get("ros2")
    if not isinstance(ros2, Mapping):
        rep.notes.append("the log did not come from a bag: only the outputs are written")
        return []
    streams: list[tuple[str, str, list[tuple[int, Any]]]] = []
    inputs = ros2.get("inputs", {})
    votes = log.votes.sort("seq")
    for b, spec in inputs.items():
        topic = str(spec["topic"])
        if topic == out_topic:
            raise BagError(f"the output topic {out_topic} is the input topic of {b!r}")
        df = votes.filter(votes["behavior"] == b)
        msgs: list[tuple[int, Any]] = []
        cur: dict[str, float] = {}
        cur_t: int | None = None
        for e, t, v in zip(df["effector"].to_list(), df["arrival_ns"].to_list(),
                           df["value"].to_list(), strict=True):  # fmt: skip
            if cur_t is not None and (t != cur_t or e in cur):
                msgs.append((cur_t, _twist(ts, _row(cur))))
                cur = {}
            cur[e], cur_t = v, t
        if cur_t is not None:
            msgs.append((cur_t, _twist(ts, _row(cur))))
        streams.append((topic, TWIST, msgs))
    bool_t = ts.types[BOOL]
    for s, spec in ros2.get("locks", {}).items():
        lock_df = log.readings.get(s)
        msgs = []
        if lock_df is not None:
            pairs = zip(lock_df["t_ns"].to_list(), lock_df["data"].to_list(), strict=True)
            msgs = [(int(t), bool_t(data=bool(d))) for t, d in pairs]
        streams.append((str(spec["topic"]), BOOL, msgs))
    if ros2.get("sensors"):
        rep.notes.append("other sensor topics are not written back")
    return streams


def _row(values: Mapping[str, float]) -> np.ndarray:
    r = np.zeros(6)
    for e, v in values.items():
        if e in FIELDS:
            r[FIELDS.index(e)] = v
    return r
