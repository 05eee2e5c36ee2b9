"""The log's protobuf schemas, built at run time (no ``protoc``): design §3 and §6.

- ``bbs/v1/bbs.proto`` (package ``bbs.v1``): ``Vote``, ``EffectorOutput``, ``Event`` and
  ``WorldState``. Its text is committed as ``recorders/proto/bbs/v1/bbs.proto`` and a test
  checks that the text and :func:`bbs_file` agree.
- ``bbs/v1/sensors/<sensor>.proto`` (package ``bbs.v1.sensors``): one message per sensor, its
  fields the sensor's declared ``fields`` numbered 1, 2, ... in declaration order.
- the Foxglove well-known schemas the world topics use (``foxglove.PoseInFrame``,
  ``foxglove.SceneUpdate`` and what they import), with Foxglove's exact names and numbers.

Each schema is stored in the MCAP file as a serialized ``FileDescriptorSet`` holding the
message's file and everything it imports (the ``mcap_protobuf`` convention), so a log decodes
with ``mcap`` + ``mcap-protobuf-support`` alone.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from bbs_replay.errors import ConfigError

FDP = descriptor_pb2.FieldDescriptorProto

# short type names -> (FieldDescriptorProto type, label)
_T: dict[str, int] = {
    "double": FDP.TYPE_DOUBLE,
    "float": FDP.TYPE_FLOAT,
    "int64": FDP.TYPE_INT64,
    "int32": FDP.TYPE_INT32,
    "uint32": FDP.TYPE_UINT32,
    "fixed32": FDP.TYPE_FIXED32,
    "sfixed64": FDP.TYPE_SFIXED64,
    "bool": FDP.TYPE_BOOL,
    "string": FDP.TYPE_STRING,
    "bytes": FDP.TYPE_BYTES,
}
_TYPE_NAMES = {v: k for k, v in _T.items()}

# (field name, number, type, label) where type is a short scalar name, ".pkg.Message" or
# "enum:.pkg.Enum"; label "repeated" or "".
FieldSpec = tuple[str, int, str, str]
MessageSpec = tuple[str, Sequence[FieldSpec]]

BBS_FILE = "bbs/v1/bbs.proto"
BBS_PACKAGE = "bbs.v1"
SENSOR_PACKAGE = "bbs.v1.sensors"

VOTE = "bbs.v1.Vote"
EFFECTOR_OUTPUT = "bbs.v1.EffectorOutput"
EVENT = "bbs.v1.Event"
WORLD_STATE = "bbs.v1.WorldState"
POSE_IN_FRAME = "foxglove.PoseInFrame"
SCENE_UPDATE = "foxglove.SceneUpdate"

# Every integer time is sfixed64 and n_live is fixed32, so the recorder writes these messages
# with one struct.pack each (all fields always present, in field-number order).
_BBS_MESSAGES: list[MessageSpec] = [
    (
        "Vote",
        [
            ("value", 1, "double", ""),
            ("priority", 2, "double", ""),
            ("lifetime_ns", 3, "sfixed64", ""),
            ("seq", 4, "sfixed64", ""),
            ("behavior", 5, "string", ""),
            ("effector", 6, "string", ""),
            ("cast_ns", 7, "sfixed64", ""),
            ("arrival_ns", 8, "sfixed64", ""),
        ],
    ),
    (
        "EffectorOutput",
        [
            ("value", 1, "double", ""),
            ("mode", 2, "enum:.bbs.v1.EffectorOutput.Mode", ""),
            ("n_live", 3, "fixed32", ""),
            ("winner", 4, "string", ""),
            ("clamped", 5, "bool", ""),
            ("effector", 6, "string", ""),
            ("t_ns", 7, "sfixed64", ""),
        ],
    ),
    (
        "Event",
        [
            ("kind", 1, "string", ""),
            ("component", 2, "string", ""),
            ("detail", 3, "string", ""),
            ("t_ns", 4, "sfixed64", ""),
        ],
    ),
    (
        "WorldState",
        [
            ("t_ns", 1, "sfixed64", ""),
            ("x", 2, "double", ""),
            ("y", 3, "double", ""),
            ("heading", 4, "double", ""),
            ("speed", 5, "double", ""),
            ("yaw_rate", 6, "double", ""),
            ("buoys_passed", 7, "int64", ""),
            ("movers", 8, ".bbs.v1.Mover", "repeated"),
        ],
    ),
    (
        "Mover",
        [
            ("name", 1, "string", ""),
            ("x", 2, "double", ""),
            ("y", 3, "double", ""),
            ("radius", 4, "double", ""),
        ],
    ),
]
MODE_VALUES = [("MODE_UNSPECIFIED", 0), ("FUSED", 1), ("OVERRIDE", 2), ("FALLBACK", 3), ("IDLE", 4)]

_BBS_COMMENTS = {
    "Vote": "One vote as it arrived at its effector. Topic /bbs/votes/<effector>/<behavior>;\n"
    "log_time = arrival_ns, publish_time = cast_ns.",
    "EffectorOutput": "One effector tick. Topic /bbs/effectors/<effector>; log_time = t_ns.",
    "Event": "Something that happened to a component. Topic /bbs/events; log_time = t_ns.",
    "WorldState": "Simulation ground truth. Topic /world/state; log_time = t_ns.",
    "Mover": "A moving obstacle in a WorldState.",
}

# Foxglove well-known schemas (files, package "foxglove"), as published by Foxglove.
_D, _B, _S = "double", "bool", "string"
_FOXGLOVE: list[tuple[str, list[str], MessageSpec, list[tuple[str, list[tuple[str, int]]]]]] = [
    ("foxglove/Color.proto", [], ("Color", [(n, i + 1, _D, "") for i, n in enumerate("rgba")]), []),
    (
        "foxglove/Vector3.proto",
        [],
        ("Vector3", [(n, i + 1, _D, "") for i, n in enumerate("xyz")]),
        [],
    ),
    (
        "foxglove/Point3.proto",
        [],
        ("Point3", [(n, i + 1, _D, "") for i, n in enumerate("xyz")]),
        [],
    ),
    (
        "foxglove/Quaternion.proto",
        [],
        ("Quaternion", [(n, i + 1, _D, "") for i, n in enumerate("xyzw")]),
        [],
    ),
    (
        "foxglove/Pose.proto",
        ["foxglove/Quaternion.proto", "foxglove/Vector3.proto"],
        (
            "Pose",
            [
                ("position", 1, ".foxglove.Vector3", ""),
                ("orientation", 2, ".foxglove.Quaternion", ""),
            ],
        ),
        [],
    ),
    (
        "foxglove/KeyValuePair.proto",
        [],
        ("KeyValuePair", [("key", 1, _S, ""), ("value", 2, _S, "")]),
        [],
    ),
    (
        "foxglove/ArrowPrimitive.proto",
        ["foxglove/Color.proto", "foxglove/Pose.proto"],
        (
            "ArrowPrimitive",
            [
                ("pose", 1, ".foxglove.Pose", ""),
                ("shaft_length", 2, _D, ""),
                ("shaft_diameter", 3, _D, ""),
                ("head_length", 4, _D, ""),
                ("head_diameter", 5, _D, ""),
                ("color", 6, ".foxglove.Color", ""),
            ],
        ),
        [],
    ),
    (
        "foxglove/CubePrimitive.proto",
        ["foxglove/Color.proto", "foxglove/Pose.proto", "foxglove/Vector3.proto"],
        (
            "CubePrimitive",
            [
                ("pose", 1, ".foxglove.Pose", ""),
                ("size", 2, ".foxglove.Vector3", ""),
                ("color", 3, ".foxglove.Color", ""),
            ],
        ),
        [],
    ),
    (
        "foxglove/CylinderPrimitive.proto",
        ["foxglove/Color.proto", "foxglove/Pose.proto", "foxglove/Vector3.proto"],
        (
            "CylinderPrimitive",
            [
                ("pose", 1, ".foxglove.Pose", ""),
                ("size", 2, ".foxglove.Vector3", ""),
                ("bottom_scale", 3, _D, ""),
                ("top_scale", 4, _D, ""),
                ("color", 5, ".foxglove.Color", ""),
            ],
        ),
        [],
    ),
    (
        "foxglove/LinePrimitive.proto",
        ["foxglove/Color.proto", "foxglove/Point3.proto", "foxglove/Pose.proto"],
        (
            "LinePrimitive",
            [
                ("type", 1, "enum:.foxglove.LinePrimitive.Type", ""),
                ("pose", 2, ".foxglove.Pose", ""),
                ("thickness", 3, _D, ""),
                ("scale_invariant", 4, _B, ""),
                ("points", 5, ".foxglove.Point3", "repeated"),
                ("color", 6, ".foxglove.Color", ""),
                ("colors", 7, ".foxglove.Color", "repeated"),
                ("indices", 8, "fixed32", "repeated"),
            ],
        ),
        [("Type", [("LINE_STRIP", 0), ("LINE_LOOP", 1), ("LINE_LIST", 2)])],
    ),
    (
        "foxglove/ModelPrimitive.proto",
        ["foxglove/Color.proto", "foxglove/Pose.proto", "foxglove/Vector3.proto"],
        (
            "ModelPrimitive",
            [
                ("pose", 1, ".foxglove.Pose", ""),
                ("scale", 2, ".foxglove.Vector3", ""),
                ("color", 3, ".foxglove.Color", ""),
                ("override_color", 4, _B, ""),
                ("url", 5, _S, ""),
                ("media_type", 6, _S, ""),
                ("data", 7, "bytes", ""),
            ],
        ),
        [],
    ),
    (
        "foxglove/SpherePrimitive.proto",
        ["foxglove/Color.proto", "foxglove/Pose.proto", "foxglove/Vector3.proto"],
        (
            "SpherePrimitive",
            [
                ("pose", 1, ".foxglove.Pose", ""),
                ("size", 2, ".foxglove.Vector3", ""),
                ("color", 3, ".foxglove.Color", ""),
            ],
        ),
        [],
    ),
    (
        "foxglove/TextPrimitive.proto",
        ["foxglove/Color.proto", "foxglove/Pose.proto"],
        (
            "TextPrimitive",
            [
                ("pose", 1, ".foxglove.Pose", ""),
                ("billboard", 2, _B, ""),
                ("font_size", 3, _D, ""),
                ("scale_invariant", 4, _B, ""),
                ("color", 5, ".foxglove.Color", ""),
                ("text", 6, _S, ""),
            ],
        ),
        [],
    ),
    (
        "foxglove/TriangleListPrimitive.proto",
        ["foxglove/Color.proto", "foxglove/Point3.proto", "foxglove/Pose.proto"],
        (
            "TriangleListPrimitive",
            [
                ("pose", 1, ".foxglove.Pose", ""),
                ("points", 2, ".foxglove.Point3", "repeated"),
                ("color", 3, ".foxglove.Color", ""),
                ("colors", 4, ".foxglove.Color", "repeated"),
                ("indices", 5, "fixed32", "repeated"),
            ],
        ),
        [],
    ),
    (
        "foxglove/SceneEntity.proto",
        [
            "foxglove/ArrowPrimitive.proto",
            "foxglove/CubePrimitive.proto",
            "foxglove/CylinderPrimitive.proto",
            "foxglove/KeyValuePair.proto",
            "foxglove/LinePrimitive.proto",
            "foxglove/ModelPrimitive.proto",
            "foxglove/SpherePrimitive.proto",
            "foxglove/TextPrimitive.proto",
            "foxglove/TriangleListPrimitive.proto",
            "google/protobuf/duration.proto",
            "google/protobuf/timestamp.proto",
        ],
        (
            "SceneEntity",
            [
                ("timestamp", 1, ".google.protobuf.Timestamp", ""),
                ("frame_id", 2, _S, ""),
                ("id", 3, _S, ""),
                ("lifetime", 4, ".google.protobuf.Duration", ""),
                ("frame_locked", 5, _B, ""),
                ("metadata", 6, ".foxglove.KeyValuePair", "repeated"),
                ("arrows", 7, ".foxglove.ArrowPrimitive", "repeated"),
                ("cubes", 8, ".foxglove.CubePrimitive", "repeated"),
                ("spheres", 9, ".foxglove.SpherePrimitive", "repeated"),
                ("cylinders", 10, ".foxglove.CylinderPrimitive", "repeated"),
                ("lines", 11, ".foxglove.LinePrimitive", "repeated"),
                ("triangles", 12, ".foxglove.TriangleListPrimitive", "repeated"),
                ("texts", 13, ".foxglove.TextPrimitive", "repeated"),
                ("models", 14, ".foxglove.ModelPrimitive", "repeated"),
            ],
        ),
        [],
    ),
    (
        "foxglove/SceneEntityDeletion.proto",
        ["google/protobuf/timestamp.proto"],
        (
            "SceneEntityDeletion",
            [
                ("timestamp", 1, ".google.protobuf.Timestamp", ""),
                ("type", 2, "enum:.foxglove.SceneEntityDeletion.Type", ""),
                ("id", 3, _S, ""),
            ],
        ),
        [("Type", [("MATCHING_ID", 0), ("ALL", 1)])],
    ),
    (
        "foxglove/SceneUpdate.proto",
        ["foxglove/SceneEntity.proto", "foxglove/SceneEntityDeletion.proto"],
        (
            "SceneUpdate",
            [
                ("deletions", 1, ".foxglove.SceneEntityDeletion", "repeated"),
                ("entities", 2, ".foxglove.SceneEntity", "repeated"),
            ],
        ),
        [],
    ),
    (
        "foxglove/PoseInFrame.proto",
        ["foxglove/Pose.proto", "google/protobuf/timestamp.proto"],
        (
            "PoseInFrame",
            [
                ("timestamp", 1, ".google.protobuf.Timestamp", ""),
                ("frame_id", 2, _S, ""),
                ("pose", 3, ".foxglove.Pose", ""),
            ],
        ),
        [],
    ),
]
_GOOGLE = [
    ("google/protobuf/timestamp.proto", "Timestamp"),
    ("google/protobuf/duration.proto", "Duration"),
]

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_SENSOR_TYPES = {
    "double": ("double", ""),
    "int64": ("int64", ""),
    "bool": ("bool", ""),
    "string": ("string", ""),
    "repeated double": ("double", "repeated"),
    "repeated int64": ("int64", "repeated"),
    "repeated string": ("string", "repeated"),
}


def _message(
    spec: MessageSpec, enums: Iterable[tuple[str, Sequence[tuple[str, int]]]] = ()
) -> descriptor_pb2.DescriptorProto:
    name, fields = spec
    m = descriptor_pb2.DescriptorProto(name=name)
    for ename, values in enums:
        e = m.enum_type.add(name=ename)
        for vname, num in values:
            e.value.add(name=vname, number=num)
    for fname, num, ftype, label in fields:
        f = m.field.add(name=fname, number=num, json_name=_json_name(fname))
        f.label = FDP.LABEL_REPEATED if label == "repeated" else FDP.LABEL_OPTIONAL
        if ftype.startswith("enum:"):
            f.type = FDP.TYPE_ENUM
            f.type_name = ftype[5:]
        elif ftype.startswith("."):
            f.type = FDP.TYPE_MESSAGE
            f.type_name = ftype
        else:
            f.type = _T[ftype]
    return m


def _json_name(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(p[:1].upper() + p[1:] for p in rest)


def bbs_file() -> descriptor_pb2.FileDescriptorProto:
    """``bbs/v1/bbs.proto``: the fixed messages of the format."""
    fd = descriptor_pb2.FileDescriptorProto(name=BBS_FILE, package=BBS_PACKAGE, syntax="proto3")
    for spec in _BBS_MESSAGES:
        enums = [("Mode", MODE_VALUES)] if spec[0] == "EffectorOutput" else []
        fd.message_type.append(_message(spec, enums))
    return fd


def sensor_message_name(sensor: str) -> str:
    """``range_finder`` -> ``RangeFinder`` (sensor names match ``[a-z][a-z0-9_]*``)."""
    return "".join(p[:1].upper() + p[1:] for p in sensor.split("_") if p) or "Sensor"


def sensor_file(sensor: str, fields: Mapping[str, str]) -> descriptor_pb2.FileDescriptorProto:
    """``bbs/v1/sensors/<sensor>.proto`` with message ``bbs.v1.sensors.<Name>``."""
    specs: list[FieldSpec] = []
    for i, (fname, ftype) in enumerate(fields.items()):
        if not _IDENT.match(fname):
            raise ConfigError(f"sensor {sensor!r}: field name {fname!r} is not an identifier")
        if ftype not in _SENSOR_TYPES:
            raise ConfigError(f"sensor {sensor!r}: field {fname!r} has unknown type {ftype!r}")
        scalar, label = _SENSOR_TYPES[ftype]
        specs.append((fname, i + 1, scalar, label))
    fd = descriptor_pb2.FileDescriptorProto(
        name=f"bbs/v1/sensors/{sensor}.proto", package=SENSOR_PACKAGE, syntax="proto3"
    )
    fd.message_type.append(_message((sensor_message_name(sensor), specs)))
    return fd


def foxglove_files() -> list[descriptor_pb2.FileDescriptorProto]:
    """The Foxglove files the world topics use, with google/protobuf imports, in dependency
    order."""
    out = []
    for fname, msg in _GOOGLE:
        fd = descriptor_pb2.FileDescriptorProto(
            name=fname, package="google.protobuf", syntax="proto3"
        )
        fd.message_type.append(
            _message((msg, [("seconds", 1, "int64", ""), ("nanos", 2, "int32", "")]))
        )
        out.append(fd)
    for fname, deps, spec, enums in _FOXGLOVE:
        fd = descriptor_pb2.FileDescriptorProto(name=fname, package="foxglove", syntax="proto3")
        fd.dependency.extend(deps)
        fd.message_type.append(_message(spec, enums))
        out.append(fd)
    return out


class SchemaSet:
    """A private descriptor pool holding the format's files plus one agent's sensor files.

    ``message_class(full_name)`` gives the protobuf class, ``descriptor_set(full_name)`` the
    serialized ``FileDescriptorSet`` (the message's file and all it imports) for the MCAP
    schema record.
    """

    def __init__(self, sensors: Mapping[str, Mapping[str, str]] | None = None) -> None:
        self.pool = descriptor_pool.DescriptorPool()
        self.files: dict[str, descriptor_pb2.FileDescriptorProto] = {}
        for fd in [*foxglove_files(), bbs_file()]:
            self._add(fd)
        self.sensor_types: dict[str, str] = {}
        self.sensor_fields: dict[str, dict[str, str]] = {}
        for name, fields in (sensors or {}).items():
            fd = sensor_file(name, fields)
            self._add(fd)
            self.sensor_types[name] = f"{SENSOR_PACKAGE}.{fd.message_type[0].name}"
            self.sensor_fields[name] = dict(fields)
        self._classes: dict[str, Any] = {}

    def _add(self, fd: descriptor_pb2.FileDescriptorProto) -> None:
        self.pool.Add(fd)
        self.files[fd.name] = fd

    def message_class(self, full_name: str) -> Any:
        cls = self._classes.get(full_name)
        if cls is None:
            desc = self.pool.FindMessageTypeByName(full_name)
            cls = self._classes[full_name] = message_factory.GetMessageClass(desc)
        return cls

    def descriptor_set(self, full_name: str) -> bytes:
        desc = self.pool.FindMessageTypeByName(full_name)
        fds = descriptor_pb2.FileDescriptorSet()
        seen: set[str] = set()

        def add(name: str) -> None:
            if name in seen:
                return
            seen.add(name)
            fd = self.files[name]
            for dep in fd.dependency:
                add(dep)
            fds.file.append(fd)

        add(desc.file.name)
        data: bytes = fds.SerializeToString()
        return data


# -- .proto text rendering -----------------------------------------------------------------


def proto_text(fd: descriptor_pb2.FileDescriptorProto | None = None) -> str:
    """Render a proto3 file as ``.proto`` text (the committed ``bbs.proto`` is this text)."""
    fd = fd if fd is not None else bbs_file()
    lines = [
        "// The fixed messages of the bbs log format (docs/log-format.md).",
        "// Generated by recorders.schemas.proto_text(); a test checks it matches the",
        "// descriptors the recorder builds at run time.",
        'syntax = "proto3";',
        "",
        f"package {fd.package};",
    ]
    for dep in fd.dependency:
        lines.append(f'import "{dep}";')
    for m in fd.message_type:
        lines.append("")
        for c in _BBS_COMMENTS.get(m.name, "").splitlines():
            lines.append(f"// {c}")
        lines.append(f"message {m.name} {{")
        for e in m.enum_type:
            lines.append(f"  enum {e.name} {{")
            for v in e.value:
                lines.append(f"    {v.name} = {v.number};")
            lines.append("  }")
        for f in m.field:
            if f.type in (FDP.TYPE_MESSAGE, FDP.TYPE_ENUM):
                tname = _relative(f.type_name, fd.package, m.name)
            else:
                tname = _TYPE_NAMES[f.type]
            rep = "repeated " if f.label == FDP.LABEL_REPEATED else ""
            lines.append(f"  {rep}{tname} {f.name} = {f.number};")
        lines.append("}")
    return "\n".join(lines) + "\n"


def _relative(type_name: str, package: str, message: str) -> str:
    for prefix in (f".{package}.{message}.", f".{package}."):
        if type_name.startswith(prefix):
            return type_name[len(prefix) :]
    return type_name.lstrip(".")
