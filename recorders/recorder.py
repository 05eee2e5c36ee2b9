"""``McapRecorder``: the sink that writes a run to one MCAP file (design §3).

Topics (all protobuf, schemas embedded as ``FileDescriptorSet``):

- ``/bbs/votes/<effector>/<behavior>``: ``bbs.v1.Vote``, log_time = arrival, publish_time = cast
- ``/bbs/effectors/<effector>``: ``bbs.v1.EffectorOutput``, log_time = tick
- ``/bbs/sensors/<sensor>``: ``bbs.v1.sensors.<Name>`` (the sensor's declared fields)
- ``/bbs/events``: ``bbs.v1.Event``
- ``/world/state`` (``bbs.v1.WorldState``), ``/world/boat`` (``foxglove.PoseInFrame``),
  ``/world/scene`` (``foxglove.SceneUpdate``): simulation ground truth, when there is a world

Metadata records: ``bbs.run`` (the run configuration, written first), ``bbs.world`` (the
static world geometry as JSON, when given) and ``bbs.summary`` (counts, ``interrupted`` and
the mission metrics, written at the end). See ``docs/log-format.md``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from bbs_replay.errors import ConfigError, LogError
from bbs_replay.records import EffectorOutput, Event, Reading
from bbs_replay.runlog import RunConfig, strict_json
from bbs_replay.sinks import BaseSink, RunInfo, RunSummary
from bbs_replay.vote import Vote

from .mcapio import ChunkedWriter
from .schemas import (
    EFFECTOR_OUTPUT,
    EVENT,
    POSE_IN_FRAME,
    SCENE_UPDATE,
    VOTE,
    WORLD_STATE,
    SchemaSet,
)

PROFILE = "bbs"
WORLD_FRAME = "world"


_SMALL = [bytes([i]) for i in range(128)]


def _varint(n: int) -> bytes:
    if n < 128:
        return _SMALL[n]
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _string_field(tag: int, s: str) -> bytes:
    raw = s.encode()
    return bytes([tag]) + _varint(len(raw)) + raw


def _len_field(tag: int, body: bytes) -> bytes:
    return bytes([tag]) + _varint(len(body)) + body


_U64 = (1 << 64) - 1
_WS_HEAD = struct.Struct("<BqBdBdBdBdBd")  # WorldState fields 1-6
_MOVER = struct.Struct("<BdBdBd")  # Mover x, y, radius
_POINT = struct.Struct("<BdBdBd")  # foxglove.Vector3
_QUAT = struct.Struct("<BdBdBdBd")  # foxglove.Quaternion
_COLOR = struct.Struct("<BdBdBdBd")  # foxglove.Color
_WORLD_ID = _string_field(0x12, "world")  # frame_id = 2
_POSE_POS = bytes([0x0A, _POINT.size])  # Pose.position = 1
_POSE_ORI = bytes([0x12, _QUAT.size])  # Pose.orientation = 2
_MOVER_COLOR = _len_field(0x2A, _COLOR.pack(0x09, 0.8, 0x11, 0.3, 0x19, 0.6, 0x21, 1.0))


def _stamp_bytes(t_ns: int) -> bytes:
    """google.protobuf.Timestamp (seconds = 1, nanos = 2)."""
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return b"\x08" + _varint(sec & _U64) + b"\x10" + _varint(nsec)


def _cylinder(x: float, y: float, r: float) -> bytes:
    """foxglove.CylinderPrimitive: a 1 m high disc of radius ``r`` standing at (x, y)."""
    pose = _len_field(
        0x0A,
        _POSE_POS + _POINT.pack(0x09, x, 0x11, y, 0x19, 0.5)
        + _POSE_ORI + _QUAT.pack(0x09, 0.0, 0x11, 0.0, 0x19, 0.0, 0x21, 1.0),
    )  # fmt: skip
    size = _len_field(0x12, _POINT.pack(0x09, 2 * r, 0x11, 2 * r, 0x19, 1.0))
    return pose + size + struct.pack("<BdBd", 0x19, 1.0, 0x21, 1.0) + _MOVER_COLOR


class McapRecorder(BaseSink):
    """Record a run to ``path`` (or an open binary stream).

    ``compression`` is ``"zstd"`` (default), ``"lz4"`` or ``"none"``; a chunk closes at
    ``chunk_size`` bytes or after ``flush_interval_s`` of wall time, whichever comes first.
    ``geometry`` is the world's static description (``world.geometry()``), recorded in the
    ``bbs.world`` metadata and as a ``/world/scene`` update. The file is opened at
    ``start`` and finished at ``finish``, which the runtime always calls, also after an
    error or Ctrl-C; as a context manager the recorder also finishes the file on exit.
    """

    def __init__(
        self,
        path: str | Path | IO[bytes],
        *,
        compression: str = "zstd",
        chunk_size: int = 1024 * 1024,
        geometry: Mapping[str, Any] | None = None,
        flush_interval_s: float = 1.0,
    ) -> None:
        if compression not in ("zstd", "lz4", "none"):
            raise ConfigError(f"compression must be zstd, lz4 or none, got {compression!r}")
        if not isinstance(chunk_size, int) or chunk_size < 1024:
            raise ConfigError(f"chunk_size must be an int >= 1024 bytes, got {chunk_size!r}")
        self.path = path
        self.compression = compression
        self.chunk_size = chunk_size
        self.geometry = dict(geometry) if geometry is not None else None
        self.flush_interval_s = flush_interval_s
        self._stream: IO[bytes] | None = None
        self._owns_stream = False
        self._w: ChunkedWriter | None = None
        self._schemas: SchemaSet | None = None
        self._schema_ids: dict[str, int] = {}
        self._vote_ch: dict[tuple[str, str], tuple[int, struct.Struct, bytes]] = {}
        self._out_ch: dict[tuple[str, str | None], tuple[int, struct.Struct, bytes, bytes]] = {}
        self._topic_ch: dict[str, int] = {}
        self._sensor_cls: dict[str, Any] = {}
        self._info: RunInfo | None = None
        self.counts = {"readings": 0, "votes": 0, "outputs": 0, "events": 0, "world": 0}
        self.finished = False
        self.last_t_ns = 0
        self.start_ns: int | None = None
        self.summary: RunSummary | None = None
        self._entity_ids: dict[str, bytes] = {}

    # -- context manager
    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._w is not None and not self.finished:
            self.finish(RunSummary(end_ns=self.last_t_ns, interrupted=exc_type is not None))

    # -- channels
    def _schema(self, full_name: str) -> int:
        assert self._w is not None and self._schemas is not None
        sid = self._schema_ids.get(full_name)
        if sid is None:
            data = self._schemas.descriptor_set(full_name)
            sid = self._schema_ids[full_name] = self._w.add_schema(full_name, "protobuf", data)
        return sid

    def _channel(self, topic: str, full_name: str) -> int:
        assert self._w is not None
        cid = self._topic_ch.get(topic)
        if cid is None:
            cid = self._topic_ch[topic] = self._w.add_channel(
                topic, "protobuf", self._schema(full_name)
            )
        return cid

    # -- the sink
    def start(self, run: RunInfo) -> None:
        if self._w is not None:
            raise LogError("an McapRecorder records one run; make a new one for the next run")
        self._info = run
        self.start_ns = run.start_ns
        sensors = {
            str(c["name"]): dict(c.get("fields", {}))
            for c in run.agent.get("components", [])
            if c.get("kind") == "sensor"
        }
        self._schemas = SchemaSet(sensors)
        if isinstance(self.path, str | Path):
            self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in finish()
            self._owns_stream = True
        else:
            self._stream = self.path
        self._w = ChunkedWriter(
            self._stream,
            compression=self.compression,
            chunk_size=self.chunk_size,
            flush_interval_s=self.flush_interval_s,
        )
        from bbs_replay._version import __version__

        self._w.start(profile=PROFILE, library=f"bbs-replay {__version__}")
        self._w.add_metadata("bbs.run", RunConfig.from_run_info(run).to_metadata())
        self.last_t_ns = run.start_ns
        if self.geometry is not None:
            self._w.add_metadata("bbs.world", {"geometry": _dumps(self.geometry)})
            scene = _scene_from_geometry(self._schemas, self.geometry, run.start_ns)
            if scene is not None:
                cid = self._channel("/world/scene", SCENE_UPDATE)
                self._w.add_message(cid, run.start_ns, run.start_ns, scene)

    def vote(self, vote: Vote) -> None:
        w = self._w
        if w is None:
            return
        key = (vote.effector, vote.behavior)
        ch = self._vote_ch.get(key)
        if ch is None:
            cid = self._channel(f"/bbs/votes/{vote.effector}/{vote.behavior}", VOTE)
            names = _string_field(0x2A, vote.behavior) + _string_field(0x32, vote.effector)
            st = struct.Struct(f"<BQHIQQBdBdBqBq{len(names)}sBqBq")
            ch = self._vote_ch[key] = (cid, st, names)
        cid, st, names = ch
        t = vote.arrival_ns
        record = st.pack(
            5,
            st.size - 9,
            cid,
            0,
            t,
            vote.cast_ns,
            0x09,
            vote.value,
            0x11,
            vote.priority,
            0x19,
            vote.lifetime_ns,
            0x21,
            vote.seq,
            names,
            0x39,
            vote.cast_ns,
            0x41,
            t,
        )
        w.add_record(cid, t, record)
        self.counts["votes"] += 1
        self.last_t_ns = t

    def output(self, output: EffectorOutput) -> None:
        w = self._w
        if w is None:
            return
        key = (output.effector, output.winner)
        ch = self._out_ch.get(key)
        if ch is None:
            cid = self._channel(f"/bbs/effectors/{output.effector}", EFFECTOR_OUTPUT)
            winner = _string_field(0x22, output.winner) if output.winner else b""
            eff = _string_field(0x32, output.effector)
            st = struct.Struct(f"<BQHIQQBdBBBI{len(winner)}sBB{len(eff)}sBq")
            ch = self._out_ch[key] = (cid, st, winner, eff)
        cid, st, winner, eff = ch
        t = output.t_ns
        record = st.pack(
            5, st.size - 9, cid, 0, t, t, 0x09, output.value, 0x10, output.mode, 0x1D,
            output.n_live, winner, 0x28, output.clamped, eff, 0x39, t,
        )  # fmt: skip
        w.add_record(cid, t, record)
        self.counts["outputs"] += 1
        self.last_t_ns = t

    def reading(self, reading: Reading) -> None:
        w, schemas = self._w, self._schemas
        if w is None or schemas is None:
            return
        cls = self._sensor_cls.get(reading.sensor)
        if cls is None:
            full = schemas.sensor_types.get(reading.sensor)
            if full is None:
                raise ConfigError(f"sensor {reading.sensor!r} is not in the run's agent")
            cls = self._sensor_cls[reading.sensor] = schemas.message_class(full)
            self._channel(f"/bbs/sensors/{reading.sensor}", full)
        try:  # upb builds and serializes faster than any pure-Python encoder
            data = cls(**reading.data).SerializeToString()
        except (TypeError, ValueError) as err:
            raise ConfigError(
                f"sensor {reading.sensor!r}: reading does not fit its declared fields: {err}"
            ) from err
        cid = self._topic_ch[f"/bbs/sensors/{reading.sensor}"]
        w.add_message(cid, reading.t_ns, reading.t_ns, data)
        self.counts["readings"] += 1
        self.last_t_ns = reading.t_ns

    def event(self, event: Event) -> None:
        w, schemas = self._w, self._schemas
        if w is None or schemas is None:
            return
        cid = self._channel("/bbs/events", EVENT)
        msg = schemas.message_class(EVENT)(
            kind=event.kind, component=event.component, detail=event.detail, t_ns=event.t_ns
        )
        w.add_message(cid, event.t_ns, event.t_ns, msg.SerializeToString())
        self.counts["events"] += 1
        self.last_t_ns = event.t_ns

    def world(self, t_ns: int, snapshot: Mapping[str, Any]) -> None:
        """Ground truth: ``/world/state`` (everything, exact), ``/world/boat`` (a Foxglove
        pose) and ``/world/scene`` (the moving obstacles). Encoded by hand: these fixed
        messages cost several times more through protobuf objects."""
        w = self._w
        if w is None:
            return
        boat = snapshot.get("boat")
        movers = snapshot.get("movers") or ()
        try:
            mv = [
                (str(m.get("name", "")), float(m.get("x", 0.0)), float(m.get("y", 0.0)),
                 float(m.get("radius", 0.0)))
                for m in movers
            ]  # fmt: skip
        except (TypeError, ValueError, AttributeError) as err:
            raise ConfigError(f"world snapshot: malformed movers: {err}") from err
        if isinstance(boat, Mapping):
            x, y = float(boat.get("x", 0.0)), float(boat.get("y", 0.0))
            heading = float(boat.get("heading", 0.0))
            state = _WS_HEAD.pack(
                0x09, t_ns, 0x11, x, 0x19, y, 0x21, heading,
                0x29, float(boat.get("speed", 0.0)), 0x31, float(boat.get("yaw_rate", 0.0)),
            ) + b"\x38" + _varint(int(snapshot.get("buoys_passed", 0)) & _U64)  # fmt: skip
            for name, mx, my, mr in mv:
                body = _string_field(0x0A, name) + _MOVER.pack(0x11, mx, 0x19, my, 0x21, mr)
                state += b"\x42" + _varint(len(body)) + body
            w.add_message(self._channel("/world/state", WORLD_STATE), t_ns, t_ns, state)
            pose = _len_field(0x0A, _stamp_bytes(t_ns)) + _WORLD_ID + _len_field(
                0x1A,
                _POSE_POS + _POINT.pack(0x09, x, 0x11, y, 0x19, 0.0)
                + _POSE_ORI + _QUAT.pack(0x09, 0.0, 0x11, 0.0, 0x19, math.sin(heading / 2),
                                         0x21, math.cos(heading / 2)),
            )  # fmt: skip
            w.add_message(self._channel("/world/boat", POSE_IN_FRAME), t_ns, t_ns, pose)
        if mv:
            stamp = _len_field(0x0A, _stamp_bytes(t_ns))
            ids = self._entity_ids
            scene = b"".join(
                _len_field(0x12, stamp + (ids.get(name) or ids.setdefault(
                    name, _WORLD_ID + _string_field(0x1A, f"obstacle/{name}")))
                    + _len_field(0x52, _cylinder(mx, my, mr)))
                for name, mx, my, mr in mv
            )  # fmt: skip
            w.add_message(self._channel("/world/scene", SCENE_UPDATE), t_ns, t_ns, scene)
        self.counts["world"] += 1
        self.last_t_ns = t_ns

    def finish(self, summary: RunSummary) -> None:
        if self.finished or self._w is None:
            return
        self.finished = True
        self.summary = summary
        try:
            self._w.add_metadata(
                "bbs.summary",
                {
                    "end_ns": str(summary.end_ns),
                    "readings": str(summary.readings),
                    "votes": str(summary.votes),
                    "outputs": str(summary.outputs),
                    "events": str(summary.events),
                    "refused": _dumps(summary.refused),
                    "faults": _dumps(summary.faults),
                    "interrupted": "true" if summary.interrupted else "false",
                    "mission": _dumps(summary.mission),
                },
            )
            self._w.finish()
        finally:
            if self._owns_stream and self._stream is not None:
                self._stream.close()


def _dumps(obj: Any) -> str:
    def default(o: Any) -> Any:
        if hasattr(o, "item"):  # numpy scalars
            return o.item()
        if isinstance(o, set | tuple):
            return list(o)
        return str(o)

    return strict_json(obj, default)


# -- world ground truth as Foxglove messages --------------------------------------------------


def _stamp(t_ns: int) -> dict[str, int]:
    return {"seconds": t_ns // 1_000_000_000, "nanos": t_ns % 1_000_000_000}


_COLORS = {
    "red": (0.9, 0.1, 0.1, 1.0),
    "green": (0.1, 0.7, 0.2, 1.0),
    "yellow": (0.95, 0.85, 0.1, 1.0),
    "blue": (0.1, 0.3, 0.9, 1.0),
    "white": (1.0, 1.0, 1.0, 1.0),
    "black": (0.1, 0.1, 0.1, 1.0),
}


def _color(name: Any, default: tuple[float, float, float, float]) -> dict[str, float]:
    r, g, b, a = _COLORS.get(str(name).lower(), default)
    return {"r": r, "g": g, "b": b, "a": a}


def _point(p: Any) -> dict[str, float]:
    if isinstance(p, Mapping):
        return {"x": float(p["x"]), "y": float(p["y"])}
    return {"x": float(p[0]), "y": float(p[1])}


def _disc(x: float, y: float, r: float, h: float, color: dict[str, float]) -> dict[str, Any]:
    return {
        "pose": {"position": {"x": x, "y": y, "z": h / 2}, "orientation": {"w": 1.0}},
        "size": {"x": 2 * r, "y": 2 * r, "z": h},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": color,
    }


def _entity(t_ns: int, eid: str, **prims: Any) -> dict[str, Any]:
    return {"timestamp": _stamp(t_ns), "frame_id": WORLD_FRAME, "id": eid, **prims}


def _scene_from_geometry(
    schemas: SchemaSet, geometry: Mapping[str, Any], t_ns: int
) -> bytes | None:
    """Banks as lines, buoys as spheres, obstacles and the dock as cylinders. Geometry that
    does not have this shape is kept in the ``bbs.world`` metadata only."""
    try:
        entities = []
        for i, bank in enumerate(geometry.get("banks") or []):
            pts = [_point(p) for p in bank]
            line = {
                "type": 0,
                "pose": {"orientation": {"w": 1.0}},
                "thickness": 0.3,
                "points": pts,
                "color": _color("", (0.55, 0.4, 0.25, 1.0)),
            }
            entities.append(_entity(t_ns, f"bank/{i}", lines=[line]))
        for i, b in enumerate(geometry.get("buoys") or []):
            r = float(b.get("radius", 0.5))
            sphere = {
                "pose": {
                    "position": {"x": float(b["x"]), "y": float(b["y"])},
                    "orientation": {"w": 1.0},
                },
                "size": {"x": 2 * r, "y": 2 * r, "z": 2 * r},
                "color": _color(b.get("color", ""), (1.0, 0.5, 0.0, 1.0)),
            }
            entities.append(_entity(t_ns, f"buoy/{i}", spheres=[sphere]))
        for o in geometry.get("obstacles") or []:
            if o.get("moving"):
                continue  # moving obstacles come with each world snapshot
            c = _disc(
                float(o["x"]), float(o["y"]), float(o.get("radius", 1.0)), 1.0,
                _color("", (0.4, 0.4, 0.45, 1.0)),
            )  # fmt: skip
            entities.append(_entity(t_ns, f"obstacle/{o.get('name', '')}", cylinders=[c]))
        dock = geometry.get("dock")
        if isinstance(dock, Mapping):
            c = _disc(
                float(dock["x"]), float(dock["y"]), float(dock.get("radius", 2.0)), 0.1,
                _color("", (0.2, 0.6, 1.0, 0.5)),
            )  # fmt: skip
            entities.append(_entity(t_ns, "dock", cylinders=[c]))
        if not entities:
            return None
        msg = schemas.message_class(SCENE_UPDATE)(entities=entities)
        return bytes(msg.SerializeToString())
    except (KeyError, TypeError, ValueError, AttributeError, IndexError):
        return None


def _movers_scene(schemas: SchemaSet, t_ns: int, movers: Any) -> bytes:
    entities = []
    for m in movers:
        try:
            c = _disc(
                float(m["x"]), float(m["y"]), float(m.get("radius", 1.0)), 1.0,
                _color("", (0.8, 0.3, 0.6, 1.0)),
            )  # fmt: skip
        except (KeyError, TypeError, ValueError):
            continue
        entities.append(_entity(t_ns, f"obstacle/{m.get('name', '')}", cylinders=[c]))
    return bytes(schemas.message_class(SCENE_UPDATE)(entities=entities).SerializeToString())
