"""The canal world's ground truth in a log: the one module that knows boats, buoys, movers
and docks (the simulation of ``bbs_replay.sim`` is the world that produces it).

Topics it records (docs/log-format.md, "World ground truth"):

- ``/world/state`` (``bbs.v1.WorldState``): everything, exact: the boat, ``buoys_passed``
  and the moving obstacles;
- ``/world/boat`` (``foxglove.PoseInFrame``): the boat's pose, yaw as a quaternion about z;
- ``/world/static`` (``foxglove.SceneUpdate``): once, at start, the whole static scene from
  the geometry (banks as line strips, buoys as spheres, fixed obstacles and the dock as
  cylinders, and the boat's hull in frame ``boat``), on a topic of its own so that a viewer's
  seek, which looks up each topic's latest message, always finds it;
- ``/world/scene`` (``foxglove.SceneUpdate``): at each snapshot the moving obstacles (entity
  ids ``obstacle/<name>``);
- ``/world/tf`` (``foxglove.FrameTransform``): at each snapshot the boat's frame ``boat`` in
  the frame ``world``, so a 3D view can follow the boat.

A snapshot is ``{"boat": {x, y, heading, speed, yaw_rate}, "movers": [{name, x, y, radius},
...], "buoys_passed": n}``; its tables are ``boat`` (``t_ns``, the boat's fields,
``buoys_passed``) and ``movers`` (``t_ns``, ``name``, ``x``, ``y``, ``radius``).
"""

from __future__ import annotations

import contextlib
import math
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import polars as pl

from bbs_replay.errors import ConfigError
from bbs_replay.layout import Message, ProtoFile, len_field, message, string_field, varint
from bbs_replay.worlds import foxglove as fg

NAME = "canal"
STATE_TOPIC = "/world/state"
BOAT_TOPIC = "/world/boat"
SCENE_TOPIC = "/world/scene"
STATIC_TOPIC = "/world/static"
TF_TOPIC = "/world/tf"
FRAME = "world"
BOAT_FRAME = "boat"

WORLD_STATE = message("WorldState", "bbs.v1", [
    ("t_ns", 1, "sfixed64"),
    ("x", 2, "double"),
    ("y", 3, "double"),
    ("heading", 4, "double"),
    ("speed", 5, "double"),
    ("yaw_rate", 6, "double"),
    ("buoys_passed", 7, "int64"),
    ("movers", 8, ".bbs.v1.Mover", "repeated"),
], comment="Simulation ground truth. Topic /world/state; log_time = t_ns.")  # fmt: skip
MOVER = message("Mover", "bbs.v1", [
    ("name", 1, "string"),
    ("x", 2, "double"),
    ("y", 3, "double"),
    ("radius", 4, "double"),
], comment="A moving obstacle in a WorldState.")  # fmt: skip
#: the messages this world adds to ``bbs/v1/bbs.proto`` (there since format version 1)
BBS_MESSAGES: tuple[Message, ...] = (WORLD_STATE, MOVER)

BOAT_FIELDS = ("x", "y", "heading", "speed", "yaw_rate")
MISSION_KEYS = ("buoys_passed", "buoys_total", "collisions", "docked")
#: the units of the boat's effectors (docs/simulation.md), for axis labels
EFFECTOR_UNITS = {"speed": "m/s", "turn_rate": "rad/s"}
BOAT_SCHEMA: dict[str, Any] = {
    "t_ns": pl.Int64,
    **dict.fromkeys(BOAT_FIELDS, pl.Float64),
    "buoys_passed": pl.Int64,
}
MOVERS_SCHEMA: dict[str, Any] = {
    "t_ns": pl.Int64,
    "name": pl.Utf8,
    "x": pl.Float64,
    "y": pl.Float64,
    "radius": pl.Float64,
}

# -- hand-packed encoders, derived from the declarations ------------------------------------
_U64 = (1 << 64) - 1
_WS = WORLD_STATE.fixed("t_ns", *BOAT_FIELDS)
_WS_HEAD = _WS.struct()
_WS_KEYS = _WS.keys
_WS_BUOYS = bytes([WORLD_STATE.key("buoys_passed")])
_WS_MOVER = bytes([WORLD_STATE.key("movers")])
_MOVER = MOVER.fixed("x", "y", "radius")
_MOVER_XYR = _MOVER.struct()
_MOVER_NAME = MOVER.key("name")
_VEC = fg.VECTOR3.fixed("x", "y", "z")
_VEC3 = _VEC.struct()
_QUAT = fg.QUATERNION.fixed("x", "y", "z", "w")
_QUAT4 = _QUAT.struct()
_COLOR = fg.COLOR.fixed("r", "g", "b", "a")
_CYL_SCALES = fg.CYLINDER_PRIMITIVE.fixed("bottom_scale", "top_scale")
_STAMP_SEC = bytes([fg.TIMESTAMP.key("seconds")])
_STAMP_NSEC = bytes([fg.TIMESTAMP.key("nanos")])
_POSE_POS = bytes([fg.POSE.key("position"), _VEC3.size])
_POSE_ORI = bytes([fg.POSE.key("orientation"), _QUAT4.size])
_IN_FRAME_STAMP = fg.POSE_IN_FRAME.key("timestamp")
_IN_FRAME_POSE = fg.POSE_IN_FRAME.key("pose")
_WORLD_ID = string_field(fg.POSE_IN_FRAME.key("frame_id"), FRAME)
assert fg.SCENE_ENTITY.key("frame_id") == fg.POSE_IN_FRAME.key("frame_id")
_ENTITY_STAMP = fg.SCENE_ENTITY.key("timestamp")
_ENTITY_ID = fg.SCENE_ENTITY.key("id")
_ENTITY_CYLINDERS = fg.SCENE_ENTITY.key("cylinders")
_SCENE_ENTITIES = fg.SCENE_UPDATE.key("entities")
_CYL_POSE = fg.CYLINDER_PRIMITIVE.key("pose")
_CYL_SIZE = fg.CYLINDER_PRIMITIVE.key("size")
_CYL_COLOR = fg.CYLINDER_PRIMITIVE.key("color")
_UNIT_SCALES = _CYL_SCALES.struct().pack(_CYL_SCALES.keys[0], 1.0, _CYL_SCALES.keys[1], 1.0)
_TF_STAMP = fg.FRAME_TRANSFORM.key("timestamp")
_TF_FRAMES = string_field(fg.FRAME_TRANSFORM.key("parent_frame_id"), FRAME) + string_field(
    fg.FRAME_TRANSFORM.key("child_frame_id"), BOAT_FRAME
)
_TF_TRANSLATION = bytes([fg.FRAME_TRANSFORM.key("translation"), _VEC3.size])
_TF_ROTATION = bytes([fg.FRAME_TRANSFORM.key("rotation"), _QUAT4.size])


def _interleave(keys: Sequence[int], values: Sequence[float]) -> list[Any]:
    out: list[Any] = []
    for k, v in zip(keys, values, strict=True):
        out += (k, v)
    return out


_MOVER_COLOR = len_field(
    _CYL_COLOR, _COLOR.struct().pack(*_interleave(_COLOR.keys, (0.8, 0.3, 0.6, 1.0)))
)
_VX, _VY, _VZ = _VEC.keys
_QX, _QY, _QZ, _QW = _QUAT.keys
_K_T, _K_X, _K_Y, _K_HEADING, _K_SPEED, _K_YAW = _WS_KEYS
_M_X, _M_Y, _M_R = _MOVER.keys


def _stamp_bytes(t_ns: int) -> bytes:
    """google.protobuf.Timestamp."""
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return _STAMP_SEC + varint(sec & _U64) + _STAMP_NSEC + varint(nsec)


#: the identity orientation of an upright cylinder, packed once
_UPRIGHT = _POSE_ORI + _QUAT4.pack(_QX, 0.0, _QY, 0.0, _QZ, 0.0, _QW, 1.0)


def _cylinder(x: float, y: float, r: float) -> bytes:
    """foxglove.CylinderPrimitive: a 1 m high disc of radius ``r`` standing at (x, y)."""
    pose = len_field(_CYL_POSE, _POSE_POS + _VEC3.pack(_VX, x, _VY, y, _VZ, 0.5) + _UPRIGHT)
    size = len_field(_CYL_SIZE, _VEC3.pack(_VX, 2 * r, _VY, 2 * r, _VZ, 1.0))
    return pose + size + _UNIT_SCALES + _MOVER_COLOR


# The moving obstacles' cylinders at every snapshot: every part has a fixed size, so the
# whole primitive, wrapped in its entity field, is one struct (constant bytes as "s" fields),
# the same bytes as ``_cylinder``'s (checked below, at import).
_CYL_POSE_HEAD = len_field(_CYL_POSE, _POSE_POS + _VEC3.pack(_VX, 0.0, _VY, 0.0, _VZ, 0.5)
                           + _UPRIGHT)[: -len(_POSE_POS) - _VEC3.size - len(_UPRIGHT)]  # fmt: skip
_CYL_SIZE_HEAD = bytes([_CYL_SIZE, _VEC3.size])
_CYL_TAIL = _UNIT_SCALES + _MOVER_COLOR
_CYL_LEN = len(_cylinder(0.0, 0.0, 1.0))
_CYL_FIELD = len_field(_ENTITY_CYLINDERS, b"\0" * _CYL_LEN)[:-_CYL_LEN]
_CYL_STRUCT = struct.Struct(
    f"<{len(_CYL_FIELD) + len(_CYL_POSE_HEAD) + len(_POSE_POS)}s{_VEC.fmt}"
    f"{len(_UPRIGHT) + len(_CYL_SIZE_HEAD)}s{_VEC.fmt}{len(_CYL_TAIL)}s"
)
_CYL_A = _CYL_FIELD + _CYL_POSE_HEAD + _POSE_POS
_CYL_B = _UPRIGHT + _CYL_SIZE_HEAD


def _cylinder_field(x: float, y: float, r: float) -> bytes:
    """``len_field(_ENTITY_CYLINDERS, _cylinder(x, y, r))`` in one pack."""
    return _CYL_STRUCT.pack(_CYL_A, _VX, x, _VY, y, _VZ, 0.5, _CYL_B,
                            _VX, 2 * r, _VY, 2 * r, _VZ, 1.0, _CYL_TAIL)  # fmt: skip


for _probe in ((1.5, -2.25, 0.75), (0.0, -0.0, 3.0), (1e300, 5e-324, 2.0)):
    assert _cylinder_field(*_probe) == len_field(_ENTITY_CYLINDERS, _cylinder(*_probe))
_CYL_FIELD_LEN = _CYL_STRUCT.size
_SMALL_BYTES = [bytes([i]) for i in range(128)]
# the pose's frame id, then len_field(_IN_FRAME_POSE, _POSE_POS + position + ...)'s key and
# length, then _POSE_POS
_POSE_LEN = len(_POSE_POS) + _VEC3.size + len(_POSE_ORI) + _QUAT4.size
_POSE_HEAD = _WORLD_ID + _SMALL_BYTES[_IN_FRAME_POSE] + varint(_POSE_LEN) + _POSE_POS
_TF_HEAD = _TF_FRAMES + _TF_TRANSLATION


class CanalEncoder:
    """Encodes one recording's canal snapshots (keeps the scene entity ids it has built)."""

    def __init__(self, message_class: Callable[[str], Any]) -> None:
        self._message_class = message_class
        self._entity_ids: dict[str, bytes] = {}
        self._state_heads: dict[str, bytes] = {}
        self._sec: int | None = None
        self._sec_bytes = b""
        self._nsec_bytes: dict[int, bytes] = {}
        self._entity_heads: dict[tuple[str, int], tuple[bytes, bytes]] = {}

    def scene(self, t_ns: int, geometry: Mapping[str, Any]) -> list[tuple[str, bytes]]:
        """The static scene at start (none if the geometry does not have the canal's shape:
        then it is kept in the ``bbs.world`` metadata only)."""
        scene = _scene_from_geometry(self._message_class, geometry, t_ns)
        return [] if scene is None else [(STATIC_TOPIC, scene)]

    def encode(self, t_ns: int, snapshot: Mapping[str, Any]) -> list[tuple[str, bytes]]:
        """A snapshot's messages, by hand: these fixed messages cost several times more
        through protobuf objects. Every part whose bytes depend only on a mover's name (its
        name field and the lengths around it) is built once per name and kept."""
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
        out: list[tuple[str, bytes]] = []
        # the same Timestamp in the pose, the tf and the scene (its seconds' and nanoseconds'
        # varints kept: a run's snapshots share a few nanosecond phases)
        sec, nsec = divmod(t_ns, 1_000_000_000)
        if sec != self._sec:
            self._sec, self._sec_bytes = sec, _STAMP_SEC + varint(sec & _U64)
        ns = self._nsec_bytes.get(nsec)
        if ns is None:
            if len(self._nsec_bytes) >= 4096:
                self._nsec_bytes.clear()
            ns = self._nsec_bytes[nsec] = _STAMP_NSEC + varint(nsec)
        stamp = self._sec_bytes + ns
        if type(boat) is dict or isinstance(boat, Mapping):
            x, y = float(boat.get("x", 0.0)), float(boat.get("y", 0.0))
            heading = float(boat.get("heading", 0.0))
            state = _WS_HEAD.pack(
                _K_T, t_ns, _K_X, x, _K_Y, y, _K_HEADING, heading,
                _K_SPEED, float(boat.get("speed", 0.0)),
                _K_YAW, float(boat.get("yaw_rate", 0.0)),
            ) + _WS_BUOYS + varint(int(snapshot.get("buoys_passed", 0)) & _U64)  # fmt: skip
            if mv:
                heads = self._state_heads
                parts = [state]
                for name, mx, my, mr in mv:
                    head = heads.get(name)
                    if head is None:
                        # _WS_MOVER + varint(len(body)) + body, body = name field + x, y, r
                        nf = string_field(_MOVER_NAME, name)
                        head = heads[name] = _WS_MOVER + varint(len(nf) + _MOVER_XYR.size) + nf
                    parts.append(head)
                    parts.append(_MOVER_XYR.pack(_M_X, mx, _M_Y, my, _M_R, mr))
                state = b"".join(parts)
            out.append((STATE_TOPIC, state))
            # the boat's position and yaw quaternion, packed once for the pose and the tf
            position = _VEC3.pack(_VX, x, _VY, y, _VZ, 0.0)
            rotation = _QUAT4.pack(_QX, 0.0, _QY, 0.0, _QZ, math.sin(heading / 2),
                                   _QW, math.cos(heading / 2))  # fmt: skip
            stamp_field = _SMALL_BYTES[_IN_FRAME_STAMP] + varint(len(stamp)) + stamp
            out.append((BOAT_TOPIC, b"".join(
                (stamp_field, _POSE_HEAD, position, _POSE_ORI, rotation))))  # fmt: skip
            tf_stamp = stamp_field if _TF_STAMP == _IN_FRAME_STAMP else len_field(_TF_STAMP, stamp)
            out.append((TF_TOPIC, b"".join(
                (tf_stamp, _TF_HEAD, position, _TF_ROTATION, rotation))))  # fmt: skip
        if mv:
            stamp = _SMALL_BYTES[_ENTITY_STAMP] + varint(len(stamp)) + stamp
            ids = self._entity_ids
            entity_heads = self._entity_heads
            parts = []
            for name, mx, my, mr in mv:
                key = (name, len(stamp))
                entity = entity_heads.get(key)
                if entity is None:
                    # len_field(_SCENE_ENTITIES, stamp + id + cylinder field): its key and length
                    eid = ids.get(name) or ids.setdefault(
                        name, _WORLD_ID + string_field(_ENTITY_ID, f"obstacle/{name}"))
                    entity = entity_heads[key] = (_SMALL_BYTES[_SCENE_ENTITIES] + varint(
                        len(stamp) + len(eid) + _CYL_FIELD_LEN), eid)  # fmt: skip
                parts += (entity[0], stamp, entity[1], _cylinder_field(mx, my, mr))
            out.append((SCENE_TOPIC, b"".join(parts)))
        return out


# -- the static scene, through protobuf objects (once per run) --------------------------------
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


def _entity(t_ns: int, eid: str, frame: str = FRAME, **prims: Any) -> dict[str, Any]:
    stamp = {"seconds": t_ns // 1_000_000_000, "nanos": t_ns % 1_000_000_000}
    return {"timestamp": stamp, "frame_id": frame, "id": eid, **prims}


#: the boat's hull, drawn in its own frame (``/world/tf`` moves it): a 2 m x 1 m box and an
#: arrow along its heading (+x)
_HULL = {
    "pose": {"position": {"z": 0.25}, "orientation": {"w": 1.0}},
    "size": {"x": 2.0, "y": 1.0, "z": 0.5},
    "color": {"r": 0.1, "g": 0.1, "b": 0.65, "a": 1.0},
}
_BOW = {
    "pose": {"position": {"z": 0.6}, "orientation": {"w": 1.0}},
    "shaft_length": 2.0, "shaft_diameter": 0.15, "head_length": 0.6, "head_diameter": 0.4,
    "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
}  # fmt: skip


def _scene_from_geometry(
    message_class: Callable[[str], Any], geometry: Mapping[str, Any], t_ns: int
) -> bytes | None:
    """Banks as lines, buoys as spheres, obstacles and the dock as cylinders."""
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
        entities.append(_entity(t_ns, "boat", BOAT_FRAME, cubes=[_HULL], arrows=[_BOW]))
        msg = message_class(fg.SCENE_UPDATE.full_name)(entities=entities)
        return bytes(msg.SerializeToString())
    except (KeyError, TypeError, ValueError, AttributeError, IndexError):
        return None


# -- tables ------------------------------------------------------------------------------------


def _boat_frame(rows: list[dict[str, Any]], typed: bool) -> pl.DataFrame | None:
    if not rows:
        return None
    return pl.DataFrame(rows, schema=BOAT_SCHEMA) if typed else pl.DataFrame(rows)


def _movers_frame(rows: list[dict[str, Any]], typed: bool) -> pl.DataFrame | None:
    if not rows:
        return None
    return pl.DataFrame(rows, schema=MOVERS_SCHEMA) if typed else pl.DataFrame(rows)


def _tables(boat: pl.DataFrame | None, movers: pl.DataFrame | None) -> dict[str, pl.DataFrame]:
    out = {}
    if boat is not None:
        out["boat"] = boat
    if movers is not None:
        out["movers"] = movers
    return out


class CanalCodec:
    """The canal world's :class:`~bbs_replay.worlds.WorldCodec`."""

    name = NAME
    topics: Mapping[str, str] = {
        STATE_TOPIC: WORLD_STATE.full_name,
        BOAT_TOPIC: fg.POSE_IN_FRAME.full_name,
        SCENE_TOPIC: fg.SCENE_UPDATE.full_name,
        STATIC_TOPIC: fg.SCENE_UPDATE.full_name,
        TF_TOPIC: fg.FRAME_TRANSFORM.full_name,
    }
    read_topics: tuple[str, ...] = (STATE_TOPIC,)
    mission_keys: tuple[str, ...] = MISSION_KEYS
    proto_files: tuple[ProtoFile, ...] = ()  # its messages are in bbs/v1/bbs.proto

    def claims(self, topics: Iterable[str]) -> bool:
        return STATE_TOPIC in set(topics)

    def encoder(self, message_class: Callable[[str], Any]) -> CanalEncoder:
        return CanalEncoder(message_class)

    def tables_from_snapshots(
        self, snapshots: Iterable[tuple[int, Mapping[str, Any]]]
    ) -> dict[str, pl.DataFrame]:
        """The tables of in-memory snapshots (``MemorySink.worlds``)."""
        snaps = list(snapshots)
        boat_rows = [
            {
                "t_ns": t,
                **{k: snap["boat"][k] for k in BOAT_FIELDS},
                **({"buoys_passed": snap["buoys_passed"]} if "buoys_passed" in snap else {}),
            }
            for t, snap in snaps
            if "boat" in snap
        ]
        mover_rows = [
            {"t_ns": t, "name": m["name"], "x": m["x"], "y": m["y"], "radius": m["radius"]}
            for t, snap in snaps
            for m in snap.get("movers", ())
        ]
        return _tables(_boat_frame(boat_rows, False), _movers_frame(mover_rows, False))

    def tables_from_messages(
        self, messages: Mapping[str, Sequence[tuple[int, Any]]]
    ) -> dict[str, pl.DataFrame]:
        """The tables of decoded messages of :attr:`read_topics`: ``(log_time, message)``."""
        boat_rows: list[dict[str, Any]] = []
        mover_rows: list[dict[str, Any]] = []
        for t, m in messages.get(STATE_TOPIC, ()):
            tt = m.t_ns or t
            boat_rows.append(
                {"t_ns": tt, **{k: getattr(m, k) for k in BOAT_FIELDS},
                 "buoys_passed": m.buoys_passed}
            )  # fmt: skip
            for mv in getattr(m, "movers", ()):
                mover_rows.append(
                    {"t_ns": tt, "name": mv.name, "x": mv.x, "y": mv.y, "radius": mv.radius}
                )
        return _tables(_boat_frame(boat_rows, True), _movers_frame(mover_rows, True))

    def mission(
        self,
        recorded: Mapping[str, Any] | None,
        last: Callable[[str], Any],
        geometry: Any,
    ) -> dict[str, Any]:
        """The mission metrics ``bbs info`` shows: ``recorded`` (from ``bbs.summary``), else,
        for a log whose writer died, the buoys passed so far from the last world state
        (``last(topic)`` decodes a topic's last message, None if it has none); the buoys'
        total from the static ``geometry`` when the metrics lack it. Keys :data:`MISSION_KEYS`
        first, then any others."""
        mission: dict[str, Any] = dict(recorded) if recorded is not None else {}
        if recorded is None:
            with contextlib.suppress(Exception):
                m = last(STATE_TOPIC)
                if m is not None:
                    mission = {"buoys_passed": int(m.buoys_passed)}
        if mission.get("buoys_total") is None and geometry is not None:
            with contextlib.suppress(KeyError, TypeError, ValueError):
                mission["buoys_total"] = len(geometry["buoys"])
        out = {k: mission.get(k) for k in MISSION_KEYS}
        out.update({k: v for k, v in mission.items() if k not in out})
        return out


CODEC = CanalCodec()

__all__ = ["BBS_MESSAGES", "CODEC", "MISSION_KEYS", "CanalCodec", "CanalEncoder"]
