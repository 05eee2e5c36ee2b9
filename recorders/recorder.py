"""``McapRecorder``: the sink that writes a run to one MCAP file (design §3).

Topics (all protobuf, schemas embedded as ``FileDescriptorSet``):

- ``/bbs/votes/<effector>/<behavior>``: ``bbs.v1.Vote``, log_time = arrival, publish_time = cast
- ``/bbs/effectors/<effector>``: ``bbs.v1.EffectorOutput``, log_time = tick
- ``/bbs/sensors/<sensor>``: ``bbs.v1.sensors.<Name>`` (the sensor's declared fields)
- ``/bbs/events``: ``bbs.v1.Event``
- ``/world/...``: the world's ground truth, when there is a world, as its codec
  (``bbs_replay.worlds``) encodes it; the canal's are ``/world/state``, ``/world/boat``,
  ``/world/tf``, ``/world/scene`` and ``/world/static``

Metadata records: ``bbs.run`` (the run configuration, written first), ``bbs.world`` (the
static world geometry as JSON, when given) and ``bbs.summary`` (counts, ``interrupted`` and
the mission metrics, written at the end). See ``docs/log-format.md``.
"""

from __future__ import annotations

import contextlib
import io
import struct
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.opcode import Opcode

from bbs_replay.errors import ConfigError, LogError, WriteError
from bbs_replay.layout import string_field
from bbs_replay.records import EffectorOutput, Event, Reading
from bbs_replay.runlog import RunConfig, SensorSpec, parse_components, strict_json
from bbs_replay.sinks import BaseSink, RunInfo, RunSummary
from bbs_replay.vote import Vote
from bbs_replay.worlds import DEFAULT_WORLD, WorldCodec, WorldEncoder, get_world

from .mcapio import MESSAGE_HEADER_FORMAT, RECORD_HEADER_SIZE, ChunkedWriter
from .schemas import EFFECTOR_OUTPUT, EVENT, OUTPUT_MESSAGE, VOTE, VOTE_MESSAGE, SchemaSet

PROFILE = "bbs"

# The vote and output records are packed with one struct.pack each: the MCAP message header,
# then every field, keys and fixed layouts derived from the schemas' declarations. The
# channel's constant strings (names) are packed as one "s" field.
_MSG = Opcode.MESSAGE
_VOTE_HEAD = VOTE_MESSAGE.fixed("value", "priority", "lifetime_ns", "seq")
_VOTE_TAIL = VOTE_MESSAGE.fixed("cast_ns", "arrival_ns")
_K_VALUE, _K_PRIORITY, _K_LIFETIME, _K_SEQ = _VOTE_HEAD.keys
_K_CAST, _K_ARRIVAL = _VOTE_TAIL.keys
_K_BEHAVIOR = VOTE_MESSAGE.key("behavior")
_K_EFFECTOR = VOTE_MESSAGE.key("effector")
_OUT_HEAD = OUTPUT_MESSAGE.fixed("value", "mode", "n_live")
_OUT_CLAMPED = OUTPUT_MESSAGE.fixed("clamped")
_OUT_T = OUTPUT_MESSAGE.fixed("t_ns")
_O_VALUE, _O_MODE, _O_NLIVE = _OUT_HEAD.keys
(_O_CLAMPED,) = _OUT_CLAMPED.keys
(_O_T,) = _OUT_T.keys
_O_WINNER = OUTPUT_MESSAGE.key("winner")
_O_EFFECTOR = OUTPUT_MESSAGE.key("effector")


def _vote_struct(names: bytes) -> struct.Struct:
    return struct.Struct(f"<{MESSAGE_HEADER_FORMAT}{_VOTE_HEAD.fmt}{len(names)}s{_VOTE_TAIL.fmt}")


def _output_struct(winner: bytes, eff: bytes) -> struct.Struct:
    return struct.Struct(
        f"<{MESSAGE_HEADER_FORMAT}{_OUT_HEAD.fmt}{len(winner)}s{_OUT_CLAMPED.fmt}"
        f"{len(eff)}s{_OUT_T.fmt}"
    )


# Why a hand-written reading encoder: a sensor reading through upb (build the message object
# from the dict, then serialize) cost about 6 µs, the recorder's largest cost per record in a
# simulated run. ``_reading_encoder`` derives, from a sensor's declared fields (field ``i`` is
# number ``i + 1``, as ``schemas.sensor_file`` declares it), an encoder that writes the same
# bytes upb writes (fields in number order, proto3 defaults omitted bit for bit, so ``-0.0``
# is written and ``0.0`` is not; repeated scalars packed, repeated strings not), for readings
# of plain values only (exact ``float``, ``int``, ``bool``, ``str`` and lists of them, as the
# runtime's check lets through). Anything else returns ``None`` and goes through upb, which
# also raises the errors. ``tests/test_log_bytes.py`` checks the two against each other.
_U64 = (1 << 64) - 1
_ZERO_D = struct.pack("<d", 0.0)


_BAD = object()  # a value the fast encoder leaves to upb
_I64_LO, _I64_HI = -(1 << 63), 1 << 63
_FLOAT_ONLY = {float}
_SMALL_VARINTS = [bytes([i]) for i in range(128)]


def _field_encoder(key: bytes, ftype: str) -> Any:
    """``value -> bytes`` (``b""`` for proto3's omitted default) or ``_BAD``, for one field."""
    from bbs_replay.layout import varint

    pack_d = struct.Struct("<d").pack
    if ftype == "double":

        def enc(v: Any) -> Any:
            if type(v) is not float:
                return _BAD
            b = pack_d(v)
            return b"" if b == _ZERO_D else key + b

    elif ftype == "repeated double":
        heads: dict[int, tuple[bytes, Any]] = {}  # n -> (key and length, the n doubles' pack)

        def enc(v: Any) -> Any:
            if type(v) is not list:
                return _BAD
            if not v:
                return b""
            if set(map(type, v)) != _FLOAT_ONLY:
                return _BAD
            n = len(v)
            h = heads.get(n)
            if h is None:
                h = heads[n] = (key + varint(8 * n), struct.Struct(f"<{n}d").pack)
            return h[0] + h[1](*v)

    elif ftype == "int64":

        def enc(v: Any) -> Any:
            if type(v) is not int or not _I64_LO <= v < _I64_HI:
                return _BAD
            return key + varint(v & _U64) if v else b""

    elif ftype == "bool":

        def enc(v: Any) -> Any:
            if type(v) is not bool:
                return _BAD
            return key + b"\x01" if v else b""

    elif ftype == "string":

        def enc(v: Any) -> Any:
            if type(v) is not str:
                return _BAD
            try:
                e = v.encode()
            except UnicodeEncodeError:
                return _BAD
            return key + varint(len(e)) + e if e else b""

    elif ftype == "repeated string":

        def enc(v: Any) -> Any:
            if type(v) is not list:
                return _BAD
            parts = []
            for x in v:
                if type(x) is not str:
                    return _BAD
                try:
                    e = x.encode()
                except UnicodeEncodeError:
                    return _BAD
                parts.append(key + varint(len(e)) + e)
            return b"".join(parts)

    elif ftype == "repeated int64":

        def enc(v: Any) -> Any:
            if type(v) is not list:
                return _BAD
            parts = []
            for x in v:
                if type(x) is not int or not _I64_LO <= x < _I64_HI:
                    return _BAD
                parts.append(varint(x & _U64))
            body = b"".join(parts)
            return key + varint(len(body)) + body if body else b""

    else:

        def enc(v: Any) -> Any:
            return _BAD

    return enc


def _field_by_field(fields: Mapping[str, str]) -> Any:
    """The general hand-written encoder: ``data -> bytes``, or ``None`` for upb."""
    from bbs_replay.layout import varint

    plan: list[tuple[str, Any]] = []
    for i, (name, ftype) in enumerate(fields.items()):
        wire = 2 if ftype.startswith("repeated ") or ftype == "string" else (
            1 if ftype == "double" else 0)  # fmt: skip
        plan.append((name, _field_encoder(varint((i + 1) << 3 | wire), ftype)))
    known = frozenset(fields)
    bad = _BAD

    def encode(data: Any) -> bytes | None:
        if type(data) is not dict or not known.issuperset(data):
            return None
        out = []
        for name, enc in plan:
            v = data.get(name, bad)
            if v is bad:
                continue  # absent: the default
            b = enc(v)
            if b is bad:
                return None
            out.append(b)
        return b"".join(out)

    return encode


# Why a generated encoder on top: ``_field_by_field`` pays a loop step, a ``dict.get`` and a
# closure call per declared field (about 2-3 µs a reading, 4,880 readings a default run).
# ``_reading_encoder`` writes, from the declared fields, one straight-line function for the
# common case: a plain dict holding every declared field, scalars of the exact types, every
# double of an all-double sensor non-zero (then one ``struct.pack`` for the whole message).
# Any other reading is handed, whole, to ``_field_by_field`` (which hands what it cannot
# encode to upb), so the generated code never decides anything the general path would
# decide differently: it writes the same bytes field by field, or defers.
def _packer(heads: dict[int, tuple[bytes, Any]], key: bytes, n: int) -> tuple[bytes, Any]:
    """The key and length of a packed field of ``n`` doubles, and their pack (cached)."""
    from bbs_replay.layout import varint

    h = heads[n] = (key + varint(8 * n), struct.Struct(f"<{n}d").pack)
    return h


def _reading_encoder(fields: Mapping[str, str]) -> Any:
    """A sensor reading's encoder (see above): ``data -> bytes``, or ``None`` for upb."""
    from bbs_replay.layout import varint

    slow = _field_by_field(fields)
    if not fields:
        return slow
    env: dict[str, Any] = {
        "slow": slow, "F": _FLOAT_ONLY, "Z": _ZERO_D, "pd": struct.Struct("<d").pack,
        "LO": _I64_LO, "HI": _I64_HI, "U": _U64, "SMALL": _SMALL_VARINTS, "vi": varint,
        "mk": _packer, "BAD": _BAD, "KeyError": KeyError, "type": type, "float": float,
        "int": int, "bool": bool, "list": list, "dict": dict, "set": set, "map": map,
        "len": len,
    }  # fmt: skip
    names = list(fields)
    lines = [
        "def encode(data):",
        f"    if type(data) is not dict or len(data) != {len(names)}:",
        "        return slow(data)",
        "    try:",
    ]
    lines += [f"        v{i} = data[{name!r}]" for i, name in enumerate(names)]
    lines += ["    except KeyError:", "        return slow(data)"]
    all_double = all(fields[n] == "double" for n in names)
    for i, name in enumerate(names):
        ftype = fields[name]
        wire = 2 if ftype.startswith("repeated ") or ftype == "string" else (
            1 if ftype == "double" else 0)  # fmt: skip
        env[f"K{i}"] = varint((i + 1) << 3 | wire)
        if ftype == "double":
            lines += [f"    if type(v{i}) is not float:", "        return slow(data)"]
            if not all_double:
                lines += [f"    p{i} = pd(v{i})", f"    p{i} = K{i} + p{i} if p{i} != Z else b''"]
        elif ftype == "repeated double":
            env[f"H{i}"] = {}
            lines += [
                f"    if type(v{i}) is not list:", "        return slow(data)",
                f"    if v{i}:",
                f"        if set(map(type, v{i})) != F:", "            return slow(data)",
                f"        h = H{i}.get(len(v{i})) or mk(H{i}, K{i}, len(v{i}))",
                f"        p{i} = h[0] + h[1](*v{i})",
                "    else:", f"        p{i} = b''",
            ]  # fmt: skip
        elif ftype == "int64":
            lines += [
                f"    if type(v{i}) is not int or not LO <= v{i} < HI:",
                "        return slow(data)",
                f"    p{i} = (K{i} + (SMALL[v{i}] if 0 < v{i} < 128 else vi(v{i} & U))) "
                f"if v{i} else b''",
            ]  # fmt: skip
        elif ftype == "bool":
            env[f"T{i}"] = env[f"K{i}"] + b"\x01"
            lines += [
                f"    if type(v{i}) is not bool:", "        return slow(data)",
                f"    p{i} = T{i} if v{i} else b''",
            ]  # fmt: skip
        else:  # strings, repeated int64 and strings: the general field encoder, inline
            env[f"E{i}"] = _field_encoder(env[f"K{i}"], ftype)
            lines += [f"    p{i} = E{i}(v{i})", f"    if p{i} is BAD:", "        return None"]
    if all_double:
        env["PACK"] = struct.Struct("<" + "Bd" * len(names)).pack
        keys = [env[f"K{i}"][0] for i in range(len(names))]
        env.update({f"k{i}": k for i, k in enumerate(keys)})
        cond = " and ".join(f"v{i}" for i in range(len(names)))
        args = ", ".join(f"k{i}, v{i}" for i in range(len(names)))
        lines += [f"    if {cond}:", f"        return PACK({args})"]
        for i in range(len(names)):
            lines += [f"    p{i} = pd(v{i})", f"    p{i} = K{i} + p{i} if p{i} != Z else b''"]
    lines.append("    return b''.join((" + "".join(f"p{i}, " for i in range(len(names))) + "))")
    exec("\n".join(lines), env)  # the source is built above from field positions and types
    fn: Any = env["encode"]
    return fn


class _Guarded:
    """The recorder's stream: a write error (a full disk) becomes a :class:`WriteError`
    naming the file, and is remembered so that ``finish`` only closes what it can."""

    def __init__(self, stream: IO[bytes], name: str) -> None:
        self.stream, self.name = stream, name
        self.failed: WriteError | None = None

    def write(self, data: bytes) -> int:
        try:
            return self.stream.write(data)
        except OSError as err:
            self.failed = WriteError(self.name, err)
            raise self.failed from err

    def flush(self) -> None:
        try:
            self.stream.flush()
        except OSError as err:
            self.failed = WriteError(self.name, err)
            raise self.failed from err


class McapRecorder(BaseSink):
    """Record a run to ``path`` (or an open binary stream).

    ``compression`` is ``"zstd"`` (default), ``"lz4"`` or ``"none"``; a chunk closes at
    ``chunk_size`` bytes or after ``flush_interval_s``, whichever comes first: of log time in
    a simulated run (so one scenario and seed give byte-identical files under any machine
    load), of wall time in a real-time one. :meth:`flush` closes the open chunk now.
    ``geometry`` is the world's static description (``world.geometry()``), recorded in the
    ``bbs.world`` metadata and, through the world's codec, as its static scene. ``world``
    names the codec (``bbs_replay.worlds``) that encodes the world's snapshots, or is one.
    The file is opened at ``start`` and finished at ``finish``, which the runtime always
    calls, also after an error or Ctrl-C; as a context manager the recorder also finishes the
    file on exit. For a real-time run, wrap it in ``recorders.threaded.ThreadedRecorder``.
    ``metadata`` adds metadata records of its own (name to string values), written after
    ``bbs.run`` (``bbs filter`` writes ``bbs.filter`` so).
    """

    def __init__(
        self,
        path: str | Path | IO[bytes],
        *,
        compression: str = "zstd",
        chunk_size: int = 1024 * 1024,
        geometry: Mapping[str, Any] | None = None,
        flush_interval_s: float = 1.0,
        world: str | WorldCodec = DEFAULT_WORLD,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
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
        self.world_codec = get_world(world) if isinstance(world, str) else world
        self._world_enc: WorldEncoder | None = None
        self.metadata = {k: dict(v) for k, v in (metadata or {}).items()}
        self._stream: IO[bytes] | None = None
        self._owns_stream = False
        #: the file ``path`` names, already open (``recorders.process``'s writer is handed it)
        self._opened: IO[bytes] | None = None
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
        #: the file is whole (its summary and footer written); ``finished`` and not
        #: ``complete``: finishing was cut short (a second Ctrl-C, a write error)
        self.complete = False
        self.last_t_ns = 0
        self.start_ns: int | None = None
        self.summary: RunSummary | None = None
        self._entity_ids: dict[str, bytes] = {}
        self._guard = _Guarded(io.BytesIO(), "")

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
        specs = parse_components(run.agent, "the run's agent")
        sensors = {c.name: dict(c.fields) for c in specs if isinstance(c, SensorSpec)}
        self._schemas = SchemaSet(sensors, self.world_codec.proto_files)
        self._world_enc = self.world_codec.encoder(self._schemas.message_class)
        if isinstance(self.path, str | Path):
            if self._opened is not None:  # opened by another process (recorders.process)
                self._stream, self._opened = self._opened, None
            else:
                try:
                    self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in finish()
                except OSError as err:
                    raise WriteError(self.path, err) from err
            self._owns_stream = True
        else:
            self._stream = self.path
        name = str(self.path) if isinstance(self.path, str | Path) else str(
            getattr(self.path, "name", "<stream>"))  # fmt: skip
        self._guard = _Guarded(self._stream, name)
        self._w = ChunkedWriter(
            self._guard,  # type: ignore[arg-type]
            compression=self.compression,
            chunk_size=self.chunk_size,
            flush_interval_s=self.flush_interval_s,
            flush_clock="log" if run.clock == "sim" else "wall",
        )
        from bbs_replay._version import __version__

        self._w.start(profile=PROFILE, library=f"bbs-replay {__version__}")
        self._w.add_metadata("bbs.run", RunConfig.from_run_info(run).to_metadata())
        for name, values in self.metadata.items():
            self._w.add_metadata(name, values)
        self.last_t_ns = run.start_ns
        if self.geometry is not None:
            self._w.add_metadata("bbs.world", {"geometry": _dumps(self.geometry)})
            t = run.start_ns
            for topic, data in self._world_enc.scene(t, self.geometry):
                self._w.add_message(self._world_channel(topic), t, t, data)

    def vote(self, vote: Vote) -> None:
        w = self._w
        if w is None:
            return
        key = (vote.effector, vote.behavior)
        ch = self._vote_ch.get(key)
        if ch is None:
            cid = self._channel(f"/bbs/votes/{vote.effector}/{vote.behavior}", VOTE)
            names = string_field(_K_BEHAVIOR, vote.behavior) + string_field(
                _K_EFFECTOR, vote.effector
            )
            st = _vote_struct(names)
            ch = self._vote_ch[key] = (cid, st, names)
        cid, st, names = ch
        t = vote.arrival_ns
        record = st.pack(
            _MSG, st.size - RECORD_HEADER_SIZE, cid, 0, t, vote.cast_ns,
            _K_VALUE, vote.value, _K_PRIORITY, vote.priority,
            _K_LIFETIME, vote.lifetime_ns, _K_SEQ, vote.seq,
            names, _K_CAST, vote.cast_ns, _K_ARRIVAL, t,
        )  # fmt: skip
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
            winner = string_field(_O_WINNER, output.winner) if output.winner else b""
            eff = string_field(_O_EFFECTOR, output.effector)
            st = _output_struct(winner, eff)
            ch = self._out_ch[key] = (cid, st, winner, eff)
        cid, st, winner, eff = ch
        t = output.t_ns
        record = st.pack(
            _MSG, st.size - RECORD_HEADER_SIZE, cid, 0, t, t, _O_VALUE, output.value,
            _O_MODE, output.mode, _O_NLIVE, output.n_live, winner, _O_CLAMPED, output.clamped,
            eff, _O_T, t,
        )  # fmt: skip
        w.add_record(cid, t, record)
        self.counts["outputs"] += 1
        self.last_t_ns = t

    def reading(self, reading: Reading) -> None:
        w, schemas = self._w, self._schemas
        if w is None or schemas is None:
            return
        ch = self._sensor_cls.get(reading.sensor)
        if ch is None:
            full = schemas.sensor_types.get(reading.sensor)
            if full is None:
                raise ConfigError(f"sensor {reading.sensor!r} is not in the run's agent")
            cid = self._channel(f"/bbs/sensors/{reading.sensor}", full)
            ch = self._sensor_cls[reading.sensor] = (
                cid, schemas.message_class(full),
                _reading_encoder(schemas.sensor_fields[reading.sensor]),
            )  # fmt: skip
        cid, cls, fast = ch
        data = fast(reading.data)
        if data is None:  # not plain values: upb converts, or names what does not fit
            try:
                data = cls(**reading.data).SerializeToString()
            except (TypeError, ValueError) as err:
                raise ConfigError(
                    f"sensor {reading.sensor!r}: reading does not fit its declared fields: {err}"
                ) from err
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

    def _world_channel(self, topic: str) -> int:
        cid = self._topic_ch.get(topic)
        if cid is None:
            schema = self.world_codec.topics.get(topic)
            if schema is None:
                raise ConfigError(
                    f"world codec {self.world_codec.name!r} wrote topic {topic!r}, "
                    "which is not among its topics"
                )
            cid = self._channel(topic, schema)
        return cid

    def world(self, t_ns: int, snapshot: Mapping[str, Any]) -> None:
        """Ground truth, as the world's codec encodes it (the canal's: ``/world/state``,
        ``/world/boat``, ``/world/tf`` and ``/world/scene``)."""
        w, enc = self._w, self._world_enc
        if w is None or enc is None:
            return
        channels = self._topic_ch
        messages = enc.encode(t_ns, snapshot)
        records = None
        if type(messages) is list:  # every topic known: the messages added in one call
            with contextlib.suppress(KeyError, TypeError):
                records = [(channels[topic], data) for topic, data in messages]
        if records is not None:
            w.add_messages(t_ns, records)
        else:  # a new topic (its channel record goes just before its message), or any other
            for topic, data in messages:  # iterable or odd topic: one by one, as it comes
                cid = channels.get(topic)
                w.add_message(self._world_channel(topic) if cid is None else cid, t_ns, t_ns, data)
        self.counts["world"] += 1
        self.last_t_ns = t_ns

    def flush(self) -> None:
        """Close the open chunk and flush the file (a no-op before start or after finish)."""
        if self._w is not None and not self.finished:
            self._w.close_chunk()

    def finish(self, summary: RunSummary) -> None:
        if self.finished or self._w is None:
            return
        self.finished = True
        self.summary = summary
        if self._guard.failed is not None:  # the disk is full: keep what is on it
            self._close_after_failure()
            return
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
                    "deadline_misses": _dumps(summary.deadline_misses),
                    "dropped": _dumps(summary.dropped),
                },
            )
            self._w.finish()
            self.complete = True
        except WriteError:
            self._close_after_failure()
            raise
        finally:
            if self._owns_stream and self._stream is not None and not self._stream.closed:
                self._stream.close()

    def _close_after_failure(self) -> None:
        """After a write error: flush and close what can be, never raise again. The file
        holds the chunks completed before the error (``bbs recover`` makes it whole)."""
        if self._owns_stream and self._stream is not None:
            with contextlib.suppress(OSError):
                self._stream.flush()
            with contextlib.suppress(OSError):
                self._stream.close()


def _dumps(obj: Any) -> str:
    def default(o: Any) -> Any:
        if hasattr(o, "item"):  # numpy scalars
            return o.item()
        if isinstance(o, set | tuple):
            return list(o)
        return str(o)

    return strict_json(obj, default)
