"""The log's protobuf schemas, built at run time (no ``protoc``): design §3 and §6.

Every message is declared once (:mod:`bbs_replay.layout`: field names, numbers, types); the
descriptors here, the recorder's hand-packed encoders and the world codecs' are derived from
those declarations.

- ``bbs/v1/bbs.proto`` (package ``bbs.v1``): ``Vote``, ``EffectorOutput``, ``Event``, and
  the canal world's ``WorldState`` and ``Mover``. Its text is committed as
  ``recorders/proto/bbs/v1/bbs.proto`` and a test checks that the text and :func:`bbs_file`
  agree.
- ``bbs/v1/sensors/<sensor>.proto`` (package ``bbs.v1.sensors``): one message per sensor, its
  fields the sensor's declared ``fields`` numbered 1, 2, ... in declaration order.
- the Foxglove well-known schemas the world topics use (``foxglove.PoseInFrame``,
  ``foxglove.SceneUpdate`` and what they import), with Foxglove's exact names and numbers.

Each schema is stored in the MCAP file as a serialized ``FileDescriptorSet`` holding the
message's file and everything it imports (the ``mcap_protobuf`` convention), so a log decodes
with ``mcap`` + ``mcap-protobuf-support`` alone.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Mapping, Sequence
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from bbs_replay.errors import ConfigError
from bbs_replay.layout import Enum, Message, ProtoFile, message
from bbs_replay.records import Mode
from bbs_replay.worlds import canal, foxglove

FDP = descriptor_pb2.FieldDescriptorProto

# short type names -> FieldDescriptorProto type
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

BBS_FILE = "bbs/v1/bbs.proto"
BBS_PACKAGE = "bbs.v1"
SENSOR_PACKAGE = "bbs.v1.sensors"

# Every integer time is sfixed64 and n_live is fixed32, so the recorder writes these messages
# with one struct.pack each (all fields always present, in field-number order).
VOTE_MESSAGE = message("Vote", BBS_PACKAGE, [
    ("value", 1, "double"),
    ("priority", 2, "double"),
    ("lifetime_ns", 3, "sfixed64"),
    ("seq", 4, "sfixed64"),
    ("behavior", 5, "string"),
    ("effector", 6, "string"),
    ("cast_ns", 7, "sfixed64"),
    ("arrival_ns", 8, "sfixed64"),
], comment="One vote as it arrived at its effector. Topic /bbs/votes/<effector>/<behavior>;\n"
   "log_time = arrival_ns, publish_time = cast_ns.")  # fmt: skip
#: the protobuf enum ``bbs.v1.EffectorOutput.Mode``: :class:`bbs_replay.records.Mode`, with 0
MODE_VALUES: tuple[tuple[str, int], ...] = (
    ("MODE_UNSPECIFIED", 0),
    *((m.name, int(m)) for m in Mode),
)
OUTPUT_MESSAGE = message("EffectorOutput", BBS_PACKAGE, [
    ("value", 1, "double"),
    ("mode", 2, "enum:.bbs.v1.EffectorOutput.Mode"),
    ("n_live", 3, "fixed32"),
    ("winner", 4, "string"),
    ("clamped", 5, "bool"),
    ("effector", 6, "string"),
    ("t_ns", 7, "sfixed64"),
], enums=[Enum("Mode", MODE_VALUES)],
   comment="One effector tick. Topic /bbs/effectors/<effector>; log_time = t_ns.")  # fmt: skip
EVENT_MESSAGE = message("Event", BBS_PACKAGE, [
    ("kind", 1, "string"),
    ("component", 2, "string"),
    ("detail", 3, "string"),
    ("t_ns", 4, "sfixed64"),
], comment="Something that happened to a component. Topic /bbs/events; "
   "log_time = t_ns.")  # fmt: skip

#: ``bbs/v1/bbs.proto``. Format version 1 also holds the canal world's ground-truth messages
#: (``WorldState``, ``Mover``, declared by :mod:`bbs_replay.worlds.canal`); another world
#: brings its own files (``WorldCodec.proto_files``).
BBS_PROTO = ProtoFile(
    BBS_FILE, BBS_PACKAGE, (VOTE_MESSAGE, OUTPUT_MESSAGE, EVENT_MESSAGE, *canal.BBS_MESSAGES)
)

VOTE = VOTE_MESSAGE.full_name
EFFECTOR_OUTPUT = OUTPUT_MESSAGE.full_name
EVENT = EVENT_MESSAGE.full_name
WORLD_STATE = canal.WORLD_STATE.full_name
POSE_IN_FRAME = foxglove.POSE_IN_FRAME.full_name
SCENE_UPDATE = foxglove.SCENE_UPDATE.full_name

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")  # fullmatch: "$" would let "x\n" through
_SENSOR_TYPES = {
    "double": ("double", ""),
    "int64": ("int64", ""),
    "bool": ("bool", ""),
    "string": ("string", ""),
    "repeated double": ("double", "repeated"),
    "repeated int64": ("int64", "repeated"),
    "repeated string": ("string", "repeated"),
}


def _message(spec: Message) -> descriptor_pb2.DescriptorProto:
    m = descriptor_pb2.DescriptorProto(name=spec.name)
    for enum in spec.enums:
        e = m.enum_type.add(name=enum.name)
        for vname, num in enum.values:
            e.value.add(name=vname, number=num)
    for fs in spec.fields:
        f = m.field.add(name=fs.name, number=fs.number, json_name=_json_name(fs.name))
        f.label = FDP.LABEL_REPEATED if fs.repeated else FDP.LABEL_OPTIONAL
        if fs.type.startswith("enum:"):
            f.type = FDP.TYPE_ENUM
            f.type_name = fs.type[5:]
        elif fs.type.startswith("."):
            f.type = FDP.TYPE_MESSAGE
            f.type_name = fs.type
        else:
            f.type = _T[fs.type]
    return m


def file_proto(spec: ProtoFile) -> descriptor_pb2.FileDescriptorProto:
    """The descriptor of a declared ``.proto`` file (a fresh object each call)."""
    return descriptor_pb2.FileDescriptorProto.FromString(_file_bytes(spec))


# Every recorder registers the same format and Foxglove files (25 messages): building their
# descriptors field by field cost about 1 ms a recording, as much as a hundred votes. The
# serialized descriptor of each declared file is built once and parsed again per call.
@functools.lru_cache(maxsize=64)
def _file_bytes(spec: ProtoFile) -> bytes:
    fd = descriptor_pb2.FileDescriptorProto(name=spec.name, package=spec.package, syntax="proto3")
    fd.dependency.extend(spec.dependencies)
    for m in spec.messages:
        fd.message_type.append(_message(m))
    data: bytes = fd.SerializeToString()
    return data


def _json_name(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(p[:1].upper() + p[1:] for p in rest)


def bbs_file() -> descriptor_pb2.FileDescriptorProto:
    """``bbs/v1/bbs.proto``: the fixed messages of the format."""
    return file_proto(BBS_PROTO)


def sensor_message_name(sensor: str) -> str:
    """``range_finder`` -> ``RangeFinder`` (sensor names match ``[a-z][a-z0-9_]*``)."""
    return "".join(p[:1].upper() + p[1:] for p in sensor.split("_") if p) or "Sensor"


def sensor_file(sensor: str, fields: Mapping[str, str]) -> descriptor_pb2.FileDescriptorProto:
    """``bbs/v1/sensors/<sensor>.proto`` with message ``bbs.v1.sensors.<Name>``."""
    specs: list[tuple[str, int, str, str]] = []
    for i, (fname, ftype) in enumerate(fields.items()):
        if not _IDENT.fullmatch(fname):
            raise ConfigError(f"sensor {sensor!r}: field name {fname!r} is not an identifier")
        if ftype not in _SENSOR_TYPES:
            raise ConfigError(f"sensor {sensor!r}: field {fname!r} has unknown type {ftype!r}")
        scalar, label = _SENSOR_TYPES[ftype]
        specs.append((fname, i + 1, scalar, label))
    return file_proto(
        ProtoFile(
            f"bbs/v1/sensors/{sensor}.proto",
            SENSOR_PACKAGE,
            (message(sensor_message_name(sensor), SENSOR_PACKAGE, specs),),
        )
    )


def foxglove_files() -> list[descriptor_pb2.FileDescriptorProto]:
    """The Foxglove files the world topics use, with google/protobuf imports, in dependency
    order."""
    return [file_proto(f) for f in foxglove.FILES]


class SchemaSet:
    """A private descriptor pool holding the format's files, a world codec's own files
    (``world_files``) and one agent's sensor files.

    ``message_class(full_name)`` gives the protobuf class, ``descriptor_set(full_name)`` the
    serialized ``FileDescriptorSet`` (the message's file and all it imports) for the MCAP
    schema record.
    """

    def __init__(
        self,
        sensors: Mapping[str, Mapping[str, str]] | None = None,
        world_files: Sequence[ProtoFile] = (),
    ) -> None:
        self.pool = descriptor_pool.DescriptorPool()
        self.files: dict[str, descriptor_pb2.FileDescriptorProto] = {}
        for fd in [*foxglove_files(), bbs_file(), *(file_proto(f) for f in world_files)]:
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
        for c in _COMMENTS.get(m.name, "").splitlines():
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


_COMMENTS = {m.name: m.comment for m in BBS_PROTO.messages}


def _relative(type_name: str, package: str, message: str) -> str:
    for prefix in (f".{package}.{message}.", f".{package}."):
        if type_name.startswith(prefix):
            return type_name[len(prefix) :]
    return type_name.lstrip(".")
