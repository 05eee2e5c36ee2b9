"""World codecs: what a world's ground truth looks like in a log, behind one interface.

A world (the canal simulation, or a user's own) hands the runtime snapshots
(``Sink.world(t_ns, snapshot)``). Its :class:`WorldCodec` says which ``/world/...`` topics
and schemas it records, encodes a snapshot (and the static geometry) into messages, and
turns those messages, or in-memory snapshots, back into named tables (``RunLog.world``) and
mission metrics (``bbs info``). Codecs are registered by name in :data:`WORLDS`, like
rosbags' storage plugins; the built-ins register here. Pure data about the format: no
simulation and no MCAP code.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Protocol

import polars as pl

from bbs_replay.errors import ConfigError
from bbs_replay.layout import ProtoFile

from . import canal


class WorldEncoder(Protocol):
    """Encodes one recording's world messages (it may keep state across snapshots)."""

    def scene(self, t_ns: int, geometry: Mapping[str, Any]) -> list[tuple[str, bytes]]:
        """``(topic, protobuf bytes)`` of the static world at start (may be empty)."""
        ...

    def encode(self, t_ns: int, snapshot: Mapping[str, Any]) -> list[tuple[str, bytes]]:
        """``(topic, protobuf bytes)`` of one snapshot, in the order to write them."""
        ...


class WorldCodec(Protocol):
    """A world's ground truth in a log (see ``docs/log-format.md``, "Adding a world")."""

    @property
    def name(self) -> str:
        """The registry name."""
        ...

    @property
    def topics(self) -> Mapping[str, str]:
        """Every topic it records -> the full name of its message type."""
        ...

    @property
    def read_topics(self) -> Sequence[str]:
        """The topics the reader decodes for :meth:`tables_from_messages`."""
        ...

    @property
    def mission_keys(self) -> Sequence[str]:
        """The mission metrics ``bbs info`` always shows (None when unknown)."""
        ...

    @property
    def proto_files(self) -> Sequence[ProtoFile]:
        """``.proto`` files its messages need besides the format's own and Foxglove's."""
        ...

    def claims(self, topics: Iterable[str]) -> bool:
        """Whether a log with these topics holds this world's ground truth."""
        ...

    def encoder(self, message_class: Callable[[str], Any]) -> WorldEncoder:
        """A fresh encoder for one recording; ``message_class(full_name)`` gives protobuf
        classes for what it does not pack by hand."""
        ...

    def tables_from_snapshots(
        self, snapshots: Iterable[tuple[int, Mapping[str, Any]]]
    ) -> dict[str, pl.DataFrame]:
        """Named tables of in-memory snapshots (``from_memory``)."""
        ...

    def tables_from_messages(
        self, messages: Mapping[str, Sequence[tuple[int, Any]]]
    ) -> dict[str, pl.DataFrame]:
        """The same tables from the decoded messages of :attr:`read_topics`, by topic:
        ``(log_time, message)`` in log order."""
        ...

    def mission(
        self, recorded: Mapping[str, Any] | None, last: Callable[[str], Any], geometry: Any
    ) -> dict[str, Any]:
        """The mission metrics of a log: ``recorded`` ones (None when the log has no
        summary), completed from ``last(topic)`` (the topic's last decoded message, or
        None) and the static ``geometry``."""
        ...


WORLDS: dict[str, WorldCodec] = {canal.NAME: canal.CODEC}
#: the world a log without world topics is described with, and a recorder records
DEFAULT_WORLD = canal.NAME


def get_world(name: str) -> WorldCodec:
    """The registered codec ``name``; an unknown name suggests the closest ones."""
    codec = WORLDS.get(name)
    if codec is None:
        close = difflib.get_close_matches(name, list(WORLDS), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ConfigError(
            f"world codec {name!r} is not registered (known: {', '.join(sorted(WORLDS))}){hint}"
        )
    return codec


def world_of(topics: Iterable[str]) -> WorldCodec:
    """The registered codec that claims a log's topics, else the default world's."""
    names = list(topics)
    for codec in WORLDS.values():
        if codec.claims(names):
            return codec
    return WORLDS[DEFAULT_WORLD]


__all__ = ["DEFAULT_WORLD", "WORLDS", "WorldCodec", "WorldEncoder", "get_world", "world_of"]
