"""Protobuf message layouts, declared once (field name, number, type).

Each fixed message of the log format is one :class:`Message` value. Everything else is
derived from it: ``recorders.schemas`` builds the protobuf descriptors (and the committed
``.proto`` text), the recorder and the world codecs build their hand-packed encoders from
:meth:`Message.fixed` (struct formats and tag bytes) and :meth:`Message.key`, and the reader
decodes with the field numbers and types of the schema embedded in the file.

Pure Python and no protobuf import, so the runtime's world codecs (``bbs_replay.worlds``)
can use it without the log format package.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

# scalar type name -> (wire type, struct code of a fixed-size value, or "" for variable size).
# A bool and an enum value below 128 are one-byte varints, so they pack as "B" too.
SCALARS: dict[str, tuple[int, str]] = {
    "double": (1, "d"),
    "float": (5, "f"),
    "int64": (0, ""),
    "int32": (0, ""),
    "uint32": (0, ""),
    "fixed32": (5, "I"),
    "sfixed64": (1, "q"),
    "bool": (0, "B"),
    "string": (2, ""),
    "bytes": (2, ""),
}


@dataclass(frozen=True, slots=True)
class Field:
    """One field: ``type`` is a scalar name (:data:`SCALARS`), ``".pkg.Message"`` or
    ``"enum:.pkg.Message.Enum"``; ``label`` is ``"repeated"`` or ``""``."""

    name: str
    number: int
    type: str
    label: str = ""

    @property
    def repeated(self) -> bool:
        return self.label == "repeated"

    @property
    def wire_type(self) -> int:
        if self.type.startswith("."):
            return 2
        if self.type.startswith("enum:"):
            return 2 if self.repeated else 0
        wt = SCALARS[self.type][0]
        return 2 if self.repeated else wt  # proto3 packs repeated scalars

    @property
    def tag(self) -> int:
        """The field's key as an integer: ``number << 3 | wire type``."""
        return self.number << 3 | self.wire_type

    @property
    def struct_code(self) -> str:
        """The struct code of the field's value when it has a fixed size, else ``""``."""
        if self.repeated or self.type.startswith("."):
            return ""
        if self.type.startswith("enum:"):
            return "B"  # small enums: a one-byte varint
        return SCALARS[self.type][1]


@dataclass(frozen=True, slots=True)
class Enum:
    """An enum nested in a message: value names and numbers."""

    name: str
    values: tuple[tuple[str, int], ...]


@dataclass(frozen=True, slots=True)
class Fixed:
    """Some fields of a message, each a one-byte key then a fixed-size value: ``fmt`` is
    their struct format (no byte-order prefix) and ``keys`` their key bytes, in order, so
    ``struct.pack("<" + fmt, keys[0], v0, keys[1], v1, ...)`` encodes them."""

    fmt: str
    keys: tuple[int, ...]

    def struct(self) -> struct.Struct:
        return struct.Struct("<" + self.fmt)


@dataclass(frozen=True)
class Message:
    """A message type: its name, package, fields and nested enums."""

    name: str
    package: str
    fields: tuple[Field, ...]
    enums: tuple[Enum, ...] = ()
    comment: str = ""

    @property
    def full_name(self) -> str:
        return f"{self.package}.{self.name}"

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.fields]

    def field(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.full_name} has no field {name!r}")

    def key(self, name: str) -> int:
        """The one-byte key of field ``name`` (field numbers up to 15)."""
        tag = self.field(name).tag
        if tag >= 0x80:
            raise ValueError(f"{self.full_name}.{name}: key {tag} is not one byte")
        return tag

    def fixed(self, *names: str) -> Fixed:
        """The :class:`Fixed` layout of fields ``names`` (each of a fixed size)."""
        fmt, keys = [], []
        for name in names:
            code = self.field(name).struct_code
            if not code:
                raise ValueError(f"{self.full_name}.{name} has no fixed size")
            keys.append(self.key(name))
            fmt.append("B" + code)
        return Fixed("".join(fmt), tuple(keys))


@dataclass(frozen=True)
class ProtoFile:
    """A ``.proto`` file: its path, package, imports and messages."""

    name: str
    package: str
    messages: tuple[Message, ...]
    dependencies: tuple[str, ...] = ()


def message(
    name: str,
    package: str,
    fields: Sequence[tuple[str, int, str] | tuple[str, int, str, str]],
    *,
    enums: Sequence[Enum] = (),
    comment: str = "",
) -> Message:
    """A :class:`Message` from ``(name, number, type[, label])`` tuples."""
    return Message(name, package, tuple(Field(*f) for f in fields), tuple(enums), comment)


_SMALL = [bytes([i]) for i in range(128)]


def varint(n: int) -> bytes:
    """A non-negative integer as a protobuf varint."""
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


def len_field(key: int, body: bytes) -> bytes:
    """A length-delimited field (string, bytes or sub-message) with one-byte key ``key``."""
    return _SMALL[key] + varint(len(body)) + body


def string_field(key: int, s: str) -> bytes:
    return len_field(key, s.encode())
