"""``bbs import``: a ROS 2 bag of twist_mux inputs as a bbs log (``docs/ros2.md``).

The mapping:

- each twist_mux input topic (``geometry_msgs/Twist`` or ``TwistStamped``) is a behavior;
  each message a vote on every effector, at the message's bag time, with the input's
  priority and, as lifetime, the first nanosecond at which twist_mux says the message has
  timed out (timeout 0: never);
- each Twist component that some message sets (a non-zero bit pattern) is an effector,
  ``linear_x`` ... ``angular_z``, event-driven (it ticks on arrivals) and reading the locks;
- the mux output (``cmd_vel_out``) is the effectors' logged outputs, each moved to the
  arrival of the input message it forwards (the latest one with the same Twist bits, within
  ``match_window_ns``), so a replay fuses at the instant twist_mux did;
- each lock (``std_msgs/Bool``) is a sensor ``lock_<name>`` with field ``data``, read by
  the ``twist_mux`` policy through its context;
- other topics whose messages hold numbers and booleans only are sensors; the rest are
  counted and named as skipped.

Names are made legal (``[a-z][a-z0-9_]*``); the agent JSON's ``ros2`` object holds the
mapping, ``policy_config.twist_mux`` the mux configuration.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from bbs_replay import __version__
from bbs_replay.policies.twist_mux import mux_lifetime_ns
from bbs_replay.records import EffectorOutput, Event, Mode, Reading
from bbs_replay.sinks import RunInfo, RunSummary
from bbs_replay.vote import Vote

from ..recorder import McapRecorder
from .config import MuxConfig, MuxTopic, load_config, resolve_topic, unique_names
from .errors import BagError

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TWIST_TYPES = (TWIST, TWIST_STAMPED)
BOOL = "std_msgs/msg/Bool"
#: the effectors, in Twist order, and the message fields they come from
FIELDS = ("linear_x", "linear_y", "linear_z", "angular_x", "angular_y", "angular_z")
P_MAX = 255.0  # twist_mux's priority range is [0, 255]
NEVER_NS = 2**62  # the lifetime of a message whose timeout never expires (about 146 years)
MATCH_WINDOW_NS = 50_000_000
_PACK6 = struct.Struct("<6d")


@dataclass
class ImportReport:
    """What ``import_bag`` did, for the command to print."""

    bag: str
    out: str
    messages: int = 0
    inputs: dict[str, int] = field(default_factory=dict)  # behavior -> messages
    missing_inputs: list[str] = field(default_factory=list)  # configured topics not in the bag
    locks: dict[str, int] = field(default_factory=dict)  # sensor -> messages
    sensors: dict[str, int] = field(default_factory=dict)  # sensor -> messages
    skipped: dict[str, str] = field(default_factory=dict)  # topic -> why
    skipped_messages: int = 0
    effectors: list[str] = field(default_factory=list)
    output_topic: str = ""
    outputs: int = 0  # mux output messages
    matched: int = 0  # ... moved to the input message they forward
    max_shift_ns: int = 0  # largest |output time - input time| among the matched
    start_ns: int = 0
    end_ns: int = 0


def twist_values(msg: Any, msgtype: str) -> tuple[float, ...]:
    """The six components of a Twist or TwistStamped message, in :data:`FIELDS` order."""
    tw = msg.twist if msgtype == TWIST_STAMPED else msg
    lin, ang = tw.linear, tw.angular
    return (float(lin.x), float(lin.y), float(lin.z), float(ang.x), float(ang.y), float(ang.z))


def numeric_fields(msg: Any, prefix: str = "") -> dict[str, Any] | None:
    """A message's fields flattened (``linear_x``), if all are numbers or booleans; else
    ``None`` (strings, arrays, ...)."""
    out: dict[str, Any] = {}
    if not dataclasses.is_dataclass(msg):
        return None
    for f in dataclasses.fields(msg):
        if f.name.startswith("__"):
            continue
        value = getattr(msg, f.name)
        key = f"{prefix}{f.name}"
        if isinstance(value, bool):
            out[key] = value
        elif isinstance(value, int):
            if not -(2**63) <= value < 2**63:
                return None
            out[key] = value
        elif isinstance(value, float):
            out[key] = value
        elif dataclasses.is_dataclass(value):
            sub = numeric_fields(value, f"{key}_")
            if sub is None:
                return None
            out.update(sub)
        else:
            return None
    return out or None


def _field_type(value: Any) -> str:
    return "bool" if isinstance(value, bool) else "int64" if isinstance(value, int) else "double"


def _set(x: float) -> bool:
    return x != 0.0 or math.copysign(1.0, x) < 0.0  # -0.0 is a value too


def open_bag(bag: Path) -> Any:
    """A rosbags ``AnyReader`` over ``bag``, opened (:class:`BagError` if it is not one)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not bag.exists():
        raise BagError(f"{bag}: no such file or directory")
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except Exception as err:  # rosbags raises several types for a file that is not a bag
        detail = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise BagError(f"{bag}: not a ROS bag (MCAP, SQLite .db3, rosbag2 directory or "
                       f"ROS 1 .bag): {detail}") from err  # fmt: skip
    return reader


def import_bag(
    bag: str | Path,
    config: str | Path | MuxConfig,
    out: str | Path | IO[bytes],
    *,
    output_topic: str = "cmd_vel_out",
    namespace: str = "/",
    match_window_ns: int = MATCH_WINDOW_NS,
    compression: str = "zstd",
) -> ImportReport:
    """Read ``bag`` with the twist_mux ``config`` and write the bbs log ``out`` (a path or
    a binary stream)."""
    cfg = config if isinstance(config, MuxConfig) else load_config(config)
    bag = Path(bag)
    reader = open_bag(bag)
    try:
        return _import(reader, bag, cfg, out if not isinstance(out, str) else Path(out),
                       output_topic=output_topic,
                       namespace=namespace, match_window_ns=match_window_ns,
                       compression=compression)  # fmt: skip
    finally:
        reader.close()


@dataclass
class _Msg:
    t: int
    order: int
    topic: str
    values: Any


def _import(
    reader: Any,
    bag: Path,
    cfg: MuxConfig,
    out: Path | IO[bytes],
    *,
    output_topic: str,
    namespace: str,
    match_window_ns: int,
    compression: str,
) -> ImportReport:
    rep = ImportReport(str(bag), str(out) if isinstance(out, Path) else "-")
    types: dict[str, str] = {}
    for conn in reader.connections:
        types.setdefault(conn.topic, conn.msgtype)
    taken: set[str] = set()
    in_names = unique_names([i.name for i in cfg.inputs], "input", taken)
    lock_names = unique_names([f"lock_{k.name}" for k in cfg.locks], "lock", taken)
    in_pairs = zip(in_names, cfg.inputs, strict=True)
    in_topic = {resolve_topic(i.topic, namespace): (b, i) for b, i in in_pairs}
    lock_pairs = zip(lock_names, cfg.locks, strict=True)
    lock_topic = {resolve_topic(k.topic, namespace): (s, k) for s, k in lock_pairs}
    out_topic = resolve_topic(output_topic, namespace)
    rep.output_topic = out_topic
    for topic, (_, i) in in_topic.items():
        if topic not in types:
            rep.missing_inputs.append(f"{i.name} ({topic})")
        elif types[topic] not in TWIST_TYPES:
            raise BagError(f"{bag}: input {i.name!r} topic {topic} has type {types[topic]}, "
                           f"not {TWIST} or {TWIST_STAMPED}")  # fmt: skip
    for topic, (_, lk) in lock_topic.items():
        if topic in types and types[topic] != BOOL:
            raise BagError(f"{bag}: lock {lk.name!r} topic {topic} has type {types[topic]}, "
                           f"not {BOOL}")  # fmt: skip
    if out_topic in types and types[out_topic] not in TWIST_TYPES:
        raise BagError(f"{bag}: output topic {out_topic} has type {types[out_topic]}, "
                       f"not {TWIST} or {TWIST_STAMPED}")  # fmt: skip
    if out_topic in in_topic or out_topic in lock_topic:
        raise BagError(f"{bag}: the output topic {out_topic} is also a twist_mux input or lock")

    inputs: list[_Msg] = []
    outputs: list[_Msg] = []
    locks: list[_Msg] = []
    sensors: dict[str, list[_Msg]] = {}
    sensor_fields: dict[str, dict[str, str]] = {}
    sensor_name: dict[str, str] = {}
    other_counts: dict[str, int] = {}
    order = 0
    try:
        for conn, t, raw in reader.messages():
            order += 1
            topic = conn.topic
            if topic in in_topic or topic == out_topic:
                vals = twist_values(reader.deserialize(raw, conn.msgtype), conn.msgtype)
                (inputs if topic in in_topic else outputs).append(_Msg(t, order, topic, vals))
            elif topic in lock_topic:
                msg = reader.deserialize(raw, conn.msgtype)
                locks.append(_Msg(t, order, topic, bool(msg.data)))
            elif topic in sensor_name or topic not in rep.skipped:
                data = numeric_fields(reader.deserialize(raw, conn.msgtype))
                if topic not in sensor_name:
                    if data is None:
                        rep.skipped[topic] = f"{conn.msgtype}: not plain numbers"
                        other_counts[topic] = 1
                        continue
                    name = unique_names([topic.strip("/").replace("/", "_")], "topic", taken)[0]
                    sensor_name[topic] = name
                    sensor_fields[name] = {k: _field_type(v) for k, v in data.items()}
                name = sensor_name[topic]
                if data is None or set(data) != set(sensor_fields[name]):
                    raise BagError(f"{bag}: topic {topic}: a message does not have the fields "
                                   "of the first one")  # fmt: skip
                sensors.setdefault(name, []).append(_Msg(t, order, topic, data))
            else:
                other_counts[topic] += 1
    except BagError:
        raise
    except Exception as err:  # a damaged bag, a message that does not decode
        raise BagError(f"{bag}: cannot read the bag: {err}") from err
    rep.messages = order
    rep.skipped = {t: f"{why}, {other_counts[t]} messages" for t, why in rep.skipped.items()}
    rep.skipped_messages = sum(other_counts.values())
    for lst in (inputs, outputs, locks, *sensors.values()):
        lst.sort(key=lambda m: (m.t, m.order))

    twists = (*inputs, *outputs)
    effectors = [f for k, f in enumerate(FIELDS) if any(_set(m.values[k]) for m in twists)]
    effectors = effectors or ["linear_x"]
    cols = [FIELDS.index(e) for e in effectors]
    rep.effectors = effectors
    times = [m.t for lst in (inputs, outputs, locks, *sensors.values()) for m in lst]
    start = min(times, default=0)
    end = max(times, default=0)
    rep.start_ns, rep.end_ns = start, end

    # votes: one per input message and effector
    votes: list[Vote] = []
    seq = 0
    by_beh: dict[str, list[tuple[int, int]]] = {}  # behavior -> (arrival, lifetime)
    for m in inputs:
        b, mt = in_topic[m.topic]
        life = mux_lifetime_ns(m.t, mt.timeout_ns, NEVER_NS)
        by_beh.setdefault(b, []).append((m.t, life))
        for e, k in zip(effectors, cols, strict=True):
            votes.append(Vote(b, e, m.values[k], float(mt.priority), life, m.t, m.t, seq))
            seq += 1
    for b in in_names:
        rep.inputs[b] = len(by_beh.get(b, ()))

    ticks = _match_outputs(inputs, outputs, match_window_ns)
    out_records: list[EffectorOutput] = []
    prio = {b: float(c.priority) for b, c in zip(in_names, cfg.inputs, strict=True)}
    arrivals = {b: [a for a, _ in v] for b, v in by_beh.items()}
    for m, (t, trig) in zip(outputs, ticks, strict=True):
        winner = None if trig is None else in_topic[trig.topic][0]
        if trig is not None:
            rep.matched += 1
            rep.max_shift_ns = max(rep.max_shift_ns, abs(m.t - t))
        n_live = 0
        for b, arr in arrivals.items():
            j = bisect.bisect_right(arr, t) - 1
            if j >= 0 and t < arr[j] + by_beh[b][j][1]:
                n_live += 1
        mode = Mode.OVERRIDE if winner is not None and prio[winner] == P_MAX else Mode.FUSED
        for e, k in zip(effectors, cols, strict=True):
            out_records.append(EffectorOutput(e, t, m.values[k], mode, n_live, winner, False))
    out_records.sort(key=lambda o: o.t_ns)
    rep.outputs = len(outputs)

    readings: list[Reading] = []
    for m in locks:
        s = lock_topic[m.topic][0]
        readings.append(Reading(s, m.t, {"data": m.values}))
        rep.locks[s] = rep.locks.get(s, 0) + 1
    for s in lock_names:
        rep.locks.setdefault(s, 0)
    for name, msgs in sensors.items():
        readings += [Reading(name, m.t, m.values) for m in msgs]
        rep.sensors[name] = len(msgs)
    readings.sort(key=lambda r: r.t_ns)

    agent = _agent(cfg, bag, in_names, lock_names, in_topic, lock_topic, effectors,
                   sensor_fields, sensor_name, out_topic, bool(outputs), rep, match_window_ns,
                   namespace)  # fmt: skip
    info = RunInfo(
        package_version=f"{__version__} (bbs import)",
        policy="twist_mux",
        p_max=P_MAX,
        supersede=True,
        seed=0,
        duration_ns=max(1, end - start),
        agent=agent,
        scenario="",
        clock="wall" if start > 10**15 else "sim",
        start_ns=start,
    )
    rec = McapRecorder(out, compression=compression)
    rec.start(info)
    summary = RunSummary(end_ns=end)
    rec.event(Event(start, "started", "agent", f"imported from ROS bag {bag.name}"))
    for kind, item in _merged(readings, votes, out_records):
        if kind == 0:
            assert isinstance(item, Reading)
            rec.reading(item)
            summary.readings += 1
        elif kind == 1:
            assert isinstance(item, Vote)
            rec.vote(item)
            summary.votes += 1
        else:
            assert isinstance(item, EffectorOutput)
            rec.output(item)
            summary.outputs += 1
    rec.event(Event(end, "finished", "agent"))
    summary.events = 2
    rec.finish(summary)
    return rep


def _merged(
    readings: list[Reading], votes: list[Vote], outputs: list[EffectorOutput]
) -> Iterator[tuple[int, Reading | Vote | EffectorOutput]]:
    """Everything in time order: at equal times readings, then votes, then outputs."""
    import heapq

    merged: Iterator[tuple[int, int, int, Reading | Vote | EffectorOutput]] = heapq.merge(
        ((r.t_ns, 0, i, r) for i, r in enumerate(readings)),
        ((v.arrival_ns, 1, i, v) for i, v in enumerate(votes)),
        ((o.t_ns, 2, i, o) for i, o in enumerate(outputs)),
        key=lambda x: (x[0], x[1], x[2]),
    )
    for _, kind, _, item in merged:
        yield kind, item


def _match_outputs(
    inputs: list[_Msg], outputs: list[_Msg], window_ns: int
) -> list[tuple[int, _Msg | None]]:
    """For each mux output, the input message it forwards and the tick time: the latest
    input message at or before it with the same Twist bits (within ``window_ns``, after the
    previous match), else the earliest one after it within the window (a recorder may stamp
    the output first); unmatched outputs keep their own time."""
    by_bits: dict[bytes, list[int]] = {}
    for idx, m in enumerate(inputs):
        by_bits.setdefault(_PACK6.pack(*m.values), []).append(idx)
    prev = -1
    ticks: list[tuple[int, _Msg | None]] = []
    for m in outputs:
        cands = by_bits.get(_PACK6.pack(*m.values), [])
        times = [inputs[i].t for i in cands]
        j = bisect.bisect_right(times, m.t) - 1
        found = None
        if j >= 0 and cands[j] > prev and m.t - times[j] <= window_ns:
            found = cands[j]
        if found is None:
            j = bisect.bisect_right(times, m.t)
            while j < len(cands) and cands[j] <= prev:
                j += 1
            if j < len(cands) and times[j] - m.t <= window_ns:
                found = cands[j]
        if found is None:
            ticks.append((m.t, None))
        else:
            prev = found
            ticks.append((inputs[found].t, inputs[found]))
    return ticks


def _agent(
    cfg: MuxConfig,
    bag: Path,
    in_names: list[str],
    lock_names: list[str],
    in_topic: Mapping[str, tuple[str, MuxTopic]],
    lock_topic: Mapping[str, tuple[str, MuxTopic]],
    effectors: list[str],
    sensor_fields: Mapping[str, Mapping[str, str]],
    sensor_name: Mapping[str, str],
    out_topic: str,
    has_output: bool,
    rep: ImportReport,
    match_window_ns: int,
    namespace: str,
) -> dict[str, Any]:
    topic_of = {b: t for t, (b, _) in in_topic.items()}
    lock_of = {s: t for t, (s, _) in lock_topic.items()}
    comps: list[dict[str, Any]] = []
    for s in lock_names:
        comps.append({"name": s, "kind": "sensor", "period_ns": 0, "phase_ns": 0,
                      "jitter_ns": 0, "fields": {"data": "bool"}})  # fmt: skip
    for name, fields in sensor_fields.items():
        comps.append({"name": name, "kind": "sensor", "period_ns": 0, "phase_ns": 0,
                      "jitter_ns": 0, "fields": dict(fields)})  # fmt: skip
    for rank, b in enumerate(in_names):
        comps.append({"name": b, "kind": "behavior", "period_ns": 0, "phase_ns": 0,
                      "jitter_ns": 0, "sensors": [], "latency_ns": 0, "on_fault": "disable",
                      "enabled": True, "rank": rank})  # fmt: skip
    for e in effectors:
        comps.append({"name": e, "kind": "effector", "period_ns": 0, "phase_ns": 0,
                      "jitter_ns": 0, "lo": -math.inf, "hi": math.inf,
                      "idle": {"rule": "hold", "value": 0.0}, "trigger": "arrival",
                      "sensors": list(lock_names)})  # fmt: skip
    params = {
        "inputs": [{"behavior": b, "priority": i.priority, "timeout_ns": i.timeout_ns}
                   for b, i in zip(in_names, cfg.inputs, strict=True)],
        "locks": [{"sensor": s, "priority": k.priority, "timeout_ns": k.timeout_ns}
                  for s, k in zip(lock_names, cfg.locks, strict=True)],
    }  # fmt: skip
    ros2 = {
        "bag": bag.name,
        "config": cfg.source,
        "config_form": cfg.form,
        "namespace": namespace,
        "inputs": {b: {"name": i.name, "topic": topic_of[b], "priority": i.priority,
                       "timeout_s": i.timeout_s} for b, i in zip(in_names, cfg.inputs,
                                                                 strict=True)},
        "locks": {s: {"name": k.name, "topic": lock_of[s], "priority": k.priority,
                      "timeout_s": k.timeout_s} for s, k in zip(lock_names, cfg.locks,
                                                                strict=True)},
        "sensors": {name: topic for topic, name in sensor_name.items()},
        "effectors": {e: e.replace("_", ".") for e in effectors},
        "output": {"topic": out_topic, "present": has_output, "messages": rep.outputs,
                   "matched": rep.matched, "match_window_ns": match_window_ns},
        "skipped": dict(rep.skipped),
    }  # fmt: skip
    return {"p_max": P_MAX, "components": comps, "policy_config": {"twist_mux": params},
            "ros2": ros2}  # fmt: skip
