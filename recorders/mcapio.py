"""A lean chunked MCAP writer for the recorder's hot path.

``mcap.writer.Writer`` costs about 3 µs per message in Python; this writer appends message
records packed by the caller (one ``struct.pack``) to the open chunk and keeps the chunk's
message index as flat integer lists, about 0.5 µs per message. Every other record (header,
schema, channel, chunk, message index, metadata, summary, footer) is written with the
``mcap.records`` classes, so the file layout is the standard one: chunks followed by their
message indexes, then a summary with schemas, channels, statistics, chunk indexes, metadata
indexes and summary offsets.

Memory is bounded by ``chunk_size``, flat in the recording's length: the chunk indexes the
summary needs wait in a spooled temporary file (64 KB in memory, the rest on disk) and the
summary is streamed out at the end. A chunk is closed
when it exceeds ``chunk_size`` or when ``flush_interval_s`` has passed, and the stream is
flushed after each chunk, so a writer that dies loses at most about that much. With
``flush_clock="wall"`` the interval is wall time since the last close (checked every 16
messages); with ``flush_clock="log"`` it is log time since the chunk's first message, so the
same messages always give the same chunks, and the same bytes, whatever the machine's load.
"""

from __future__ import annotations

import array
import struct
import sys
import tempfile
import time
from collections import defaultdict
from typing import IO, Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from .checksum import crc32

MAGIC = b"\x89MCAP0\r\n"

# -- record layouts: every offset into a record is named here, once --------------------------
RECORD_HEADER = struct.Struct("<BQ")  # opcode, length of the body that follows
RECORD_HEADER_SIZE = RECORD_HEADER.size  # 9
#: a Message record's header: opcode, length, channel id, sequence, log time, publish time
MESSAGE_HEADER_FORMAT = "BQHIQQ"
MESSAGE_HEADER = struct.Struct("<" + MESSAGE_HEADER_FORMAT)
MESSAGE_HEADER_SIZE = MESSAGE_HEADER.size  # 31
_pack_header = MESSAGE_HEADER.pack
_MESSAGE = Opcode.MESSAGE
_CHUNK, _CHUNK_INDEX = Opcode.CHUNK, Opcode.CHUNK_INDEX


def _at(fmt: str, k: int) -> int:
    return struct.calcsize("<" + fmt[:k])


# byte offsets in a Message record, from its opcode
MESSAGE_LENGTH_AT = _at(MESSAGE_HEADER_FORMAT, 1)  # 1
MESSAGE_CHANNEL_AT = _at(MESSAGE_HEADER_FORMAT, 2)  # 9
MESSAGE_LOG_TIME_AT = _at(MESSAGE_HEADER_FORMAT, 4)  # 15
MESSAGE_PUBLISH_TIME_AT = _at(MESSAGE_HEADER_FORMAT, 5)  # 23
MESSAGE_DATA_AT = MESSAGE_HEADER_SIZE  # 31
#: a Message body's length before its data (channel id to publish time): 22
MESSAGE_FIXED_BODY = MESSAGE_DATA_AT - RECORD_HEADER_SIZE
#: channel id, sequence and log time, read at MESSAGE_CHANNEL_AT
MESSAGE_KEYS = struct.Struct("<" + MESSAGE_HEADER_FORMAT[2:5])
#: a MessageIndex body: channel id, byte length of the entries, then (log time, offset) pairs
MESSAGE_INDEX_HEAD = struct.Struct("<HI")
MESSAGE_INDEX_ENTRIES_AT = RECORD_HEADER_SIZE + MESSAGE_INDEX_HEAD.size  # 15
#: a Chunk body's fixed head: start time, end time, uncompressed size, uncompressed CRC; then
#: the compression (u32 length + text) and the records (u64 length + bytes)
CHUNK_HEAD = struct.Struct("<QQQI")
#: a Footer body: summary start, summary offset start, summary CRC
FOOTER_BODY = struct.Struct("<QQI")
FOOTER_SIZE = RECORD_HEADER_SIZE + FOOTER_BODY.size  # 29
COMPRESSIONS = ("zstd", "lz4", "none")


def _end(rb: RecordBuilder) -> bytes:
    data: bytes = rb.end()  # type: ignore[no-untyped-call]
    return data


_MESSAGE_INDEX = Opcode.MESSAGE_INDEX
#: a MessageIndex record's head: opcode, length, channel id, byte length of the entries
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI").pack
_CHUNK_HEAD = struct.Struct("<BQ" + CHUNK_HEAD.format[1:])  # + compression, records' length
_CHUNK_INDEX_HEAD = struct.Struct("<BQQQQQI")
_U32, _U64, _OFFSET = struct.Struct("<I").pack, struct.Struct("<Q").pack, struct.Struct("<HQ")
_LITTLE = sys.byteorder == "little"
#: the earliest log time of an empty chunk: above every u64
_NO_START = 1 << 64


def _chunk_head(start: int, end: int, size: int, crc: int, compression: str, n: int) -> bytes:
    """A Chunk record up to its compressed records (``mcap.records.Chunk.write``'s bytes)."""
    comp = compression.encode()
    body = CHUNK_HEAD.size + 4 + len(comp) + 8 + n
    return _CHUNK_HEAD.pack(_CHUNK, body, start, end, size, crc) + _U32(len(comp)) + comp + _U64(n)


def _chunk_index(
    start: int, end: int, offset: int, length: int, index_offsets: dict[int, int],
    index_length: int, compression: str, compressed: int, uncompressed: int,
) -> bytes:
    """A ChunkIndex record (``mcap.records.ChunkIndex.write``'s bytes)."""
    comp = compression.encode()
    pairs = b"".join([_OFFSET.pack(c, o) for c, o in index_offsets.items()])
    body = 8 * 4 + 4 + len(pairs) + 8 + 4 + len(comp) + 16
    return b"".join((
        _CHUNK_INDEX_HEAD.pack(_CHUNK_INDEX, body, start, end, offset, length, len(pairs)),
        pairs, _U64(index_length), _U32(len(comp)), comp, _U64(compressed), _U64(uncompressed),
    ))  # fmt: skip


def _entries(flat: list[int]) -> bytes:
    """A message index's (log time, offset) pairs as little-endian u64s."""
    if _LITTLE:
        return array.array("Q", flat).tobytes()
    return struct.pack(f"<{len(flat)}Q", *flat)


class ChunkedWriter:
    """Writes one MCAP file; call :meth:`start`, add records, then :meth:`finish`."""

    def __init__(
        self,
        stream: IO[bytes],
        *,
        compression: str = "zstd",
        chunk_size: int = 1024 * 1024,
        flush_interval_s: float = 1.0,
        flush_clock: str = "wall",
    ) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        if flush_clock not in ("wall", "log"):
            raise ValueError(f"flush_clock must be 'wall' or 'log', got {flush_clock!r}")
        self._by_log_time = flush_clock == "log"
        self._stream = stream
        self._compression = compression
        self._compress: Any = None
        if compression == "zstd":
            import zstandard

            self._compress = zstandard.ZstdCompressor(level=1).compress
        elif compression == "lz4":
            import lz4.frame  # type: ignore[import-untyped]

            self._compress = lz4.frame.compress
        self.chunk_size = chunk_size
        self.flush_interval_s = flush_interval_s
        self._buf = bytearray()
        self._index: dict[int, list[int]] = defaultdict(list)  # channel -> [t, off, t, off, ...]
        self._n_in_chunk = 0
        self._chunk_start = _NO_START
        self._chunk_end = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        # The chunk indexes, one per closed chunk, go into the summary at the end. Kept as
        # their serialized records in a spooled temporary file (in memory up to 64 KB, then on
        # disk), so that a long recording's memory stays flat: as ``ChunkIndex`` objects they
        # cost about 1.3 KB each, 4.7 MB an hour at one chunk a second.
        self._chunk_index_store: Any = None
        self._chunk_count = 0
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self.message_count = 0
        self._t_min: int | None = None
        self._t_max = 0
        self._last_flush = time.monotonic()
        self._interval_ns = round(flush_interval_s * 1e9) if flush_interval_s < 1e9 else 2**62
        self._next_check = -(2**62)
        self._rb = RecordBuilder()
        self._pos = 0
        self._crc = 0  # of the data section, for DataEnd (crc32 runs at GB/s)
        self.finished = False
        if self._by_log_time:  # a simulated run's writer: the lean bookkeeping (below)
            self.add_record = self._add_record_log  # type: ignore[method-assign]
            self.add_message = self._add_message_log  # type: ignore[method-assign]
            self.add_messages = self._add_messages_log  # type: ignore[method-assign]

    # -- records outside chunks
    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._pos += len(data)
        self._crc = crc32(data, self._crc)

    def _emit(self, record: Any) -> int:
        """Write one top-level record; return its offset."""
        offset = self._pos
        record.write(self._rb)
        self._write(_end(self._rb))
        return offset

    def start(self, profile: str = "", library: str = "bbs-replay") -> None:
        self._write(MAGIC)
        self._emit(Header(profile=profile, library=library))

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        schema.write(self._rb)
        self._buf += _end(self._rb)
        return schema.id

    def add_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
    ) -> int:
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=metadata or {},
        )
        self._channels.append(channel)
        channel.write(self._rb)
        self._buf += _end(self._rb)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record goes between chunks: the open chunk is closed first."""
        self.close_chunk()
        record = Metadata(name=name, metadata=data)
        offset = self._emit(record)
        self._metadata_indexes.append(
            MetadataIndex(offset=offset, length=self._pos - offset, name=name)
        )

    # -- messages
    # ``add_record`` and ``add_message`` run once per message (15,000 times in a default boat
    # run), so the open chunk's bookkeeping is written out in each: a call less per message.
    def add_record(self, channel_id: int, log_time: int, record: bytes) -> None:
        """Append a complete, packed Message record (``MESSAGE_HEADER`` + data)."""
        buf = self._buf
        self._index[channel_id].extend((log_time, len(buf)))
        buf += record
        n = self._n_in_chunk = self._n_in_chunk + 1
        if n == 1:
            self._chunk_start = self._chunk_end = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        if len(buf) >= self.chunk_size:
            self.close_chunk()
        elif self._by_log_time:
            if log_time - self._chunk_start >= self._interval_ns:
                self.close_chunk()
        elif not n & 15 or log_time >= self._next_check:
            self._check_wall(log_time)

    def add_message(self, channel_id: int, log_time: int, publish_time: int, data: bytes) -> None:
        buf = self._buf
        self._index[channel_id].extend((log_time, len(buf)))
        buf += _pack_header(
            _MESSAGE, MESSAGE_FIXED_BODY + len(data), channel_id, 0, log_time, publish_time
        )
        buf += data  # appended, not concatenated to the header first: one copy less
        n = self._n_in_chunk = self._n_in_chunk + 1
        if n == 1:
            self._chunk_start = self._chunk_end = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        if len(buf) >= self.chunk_size:
            self.close_chunk()
        elif self._by_log_time:
            if log_time - self._chunk_start >= self._interval_ns:
                self.close_chunk()
        elif not n & 15 or log_time >= self._next_check:
            self._check_wall(log_time)

    def add_messages(self, log_time: int, records: list[tuple[int, bytes]]) -> None:
        """``add_message(channel_id, log_time, log_time, data)`` for each ``(channel_id,
        data)`` in turn (a world snapshot's few messages), the bookkeeping in one loop: the
        same records, index entries and chunk closes as the calls one by one."""
        for channel_id, data in records:
            buf = self._buf
            self._index[channel_id].extend((log_time, len(buf)))
            buf += _pack_header(
                _MESSAGE, MESSAGE_FIXED_BODY + len(data), channel_id, 0, log_time, log_time
            )
            buf += data
            n = self._n_in_chunk = self._n_in_chunk + 1
            if n == 1:
                self._chunk_start = self._chunk_end = log_time
            elif log_time > self._chunk_end:
                self._chunk_end = log_time
            elif log_time < self._chunk_start:
                self._chunk_start = log_time
            if len(buf) >= self.chunk_size:
                self.close_chunk()
            elif self._by_log_time:
                if log_time - self._chunk_start >= self._interval_ns:
                    self.close_chunk()
            elif not n & 15 or log_time >= self._next_check:
                self._check_wall(log_time)

    # With ``flush_clock="log"`` (every simulated run) a chunk closes on its size or on log
    # time alone, so each message needs only its index entry, the chunk's earliest log time
    # (``_chunk_start``, ``_NO_START`` while the chunk is empty) and those two tests; the
    # message count and the latest log time are taken from the index when the chunk closes.
    # The same closes as the general methods above, a few attribute updates less per message
    # (15,000 messages a default run).
    def _add_record_log(self, channel_id: int, log_time: int, record: bytes) -> None:
        buf = self._buf
        self._index[channel_id].extend((log_time, len(buf)))
        buf += record
        if log_time < self._chunk_start:
            self._chunk_start = log_time
        if len(buf) >= self.chunk_size or log_time - self._chunk_start >= self._interval_ns:
            self.close_chunk()

    def _add_message_log(
        self, channel_id: int, log_time: int, publish_time: int, data: bytes
    ) -> None:
        buf = self._buf
        self._index[channel_id].extend((log_time, len(buf)))
        buf += _pack_header(
            _MESSAGE, MESSAGE_FIXED_BODY + len(data), channel_id, 0, log_time, publish_time
        )
        buf += data
        if log_time < self._chunk_start:
            self._chunk_start = log_time
        if len(buf) >= self.chunk_size or log_time - self._chunk_start >= self._interval_ns:
            self.close_chunk()

    def _add_messages_log(self, log_time: int, records: list[tuple[int, bytes]]) -> None:
        index = self._index
        for channel_id, data in records:
            buf = self._buf
            index[channel_id].extend((log_time, len(buf)))
            buf += _pack_header(
                _MESSAGE, MESSAGE_FIXED_BODY + len(data), channel_id, 0, log_time, log_time
            )
            buf += data
            if log_time < self._chunk_start:
                self._chunk_start = log_time
            if len(buf) >= self.chunk_size or log_time - self._chunk_start >= self._interval_ns:
                self.close_chunk()
                index = self._index

    def _check_wall(self, log_time: int) -> None:
        # the wall clock is read every 16 messages only (it costs as much as the rest), and
        # whenever the log's own clock has moved on by the flush interval, so that a slow
        # real-time robot (a few messages a second) is flushed about every second too
        self._next_check = log_time + self._interval_ns
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Close the open chunk (if it holds a message), write it with its message indexes,
        and flush the stream."""
        self._last_flush = time.monotonic()
        if not self._index:
            self._stream.flush()
            return
        data = bytes(self._buf)
        compressed = self._compress(data) if self._compress is not None else data
        # Why written out with struct: ``mcap.records``' Chunk, MessageIndex and ChunkIndex
        # classes write field by field through a BytesIO (about 40 µs of Python a chunk, a
        # run's 125 chunks cost as much as zstd). These are the same bytes in the same order
        # (``_chunk_head``, ``_chunk_index`` below; tests/test_log_bytes.py compares them with
        # ``mcap.records``' on random values).
        start = self._chunk_start
        end = max([max(flat[::2]) for flat in self._index.values()])
        compression = "" if self._compression == "none" else self._compression
        chunk_offset = self._pos
        self._write(_chunk_head(start, end, len(data), crc32(data), compression,
                                len(compressed)) + compressed)  # fmt: skip
        chunk_length = self._pos - chunk_offset
        index_start = self._pos
        offsets: dict[int, int] = {}
        parts = []
        pos = index_start
        counts = self._counts
        n_messages = 0
        for channel_id, flat in self._index.items():
            n = len(flat) >> 1
            entries = _entries(flat)
            rec = _MESSAGE_INDEX_HEAD(_MESSAGE_INDEX, 6 + 16 * n, channel_id, 16 * n) + entries
            offsets[channel_id] = pos
            pos += len(rec)
            parts.append(rec)
            counts[channel_id] += n
            n_messages += n
        self._write(b"".join(parts))
        if self._chunk_index_store is None:
            self._chunk_index_store = tempfile.SpooledTemporaryFile(max_size=1 << 16)  # noqa: SIM115 - closed in finish()
        self._chunk_index_store.write(_chunk_index(
            start, end, chunk_offset, chunk_length, offsets, pos - index_start, compression,
            len(compressed), len(data)))  # fmt: skip
        self._chunk_count += 1
        self.message_count += n_messages
        if self._t_min is None or start < self._t_min:
            self._t_min = start
        self._t_max = max(self._t_max, end)
        self._buf = bytearray()
        self._index = defaultdict(list)
        self._n_in_chunk = 0
        self._chunk_start = _NO_START
        self._stream.flush()

    def finish(self) -> None:
        """Close the last chunk and write the data end, the summary and the footer."""
        if self.finished:
            return
        self.close_chunk()
        # Schemas/channels registered after the last message stay in the buffer: they are
        # written in the summary only.
        self._buf = bytearray()
        self._emit(DataEnd(data_section_crc=self._crc))  # all bytes before the DataEnd record
        # The summary is written group by group as it is built, its CRC kept running, so
        # that finishing a long recording does not hold all its chunk indexes at once.
        summary_start = self._pos
        rb = RecordBuilder()
        offsets: list[SummaryOffset] = []
        crc = 0

        def put(data: bytes) -> None:
            nonlocal crc
            crc = crc32(data, crc)
            self._write(data)

        def group(opcode: int, records: list[Any] | Any) -> None:
            if not records:
                return
            start = self._pos
            if isinstance(records, list):
                for r in records:
                    r.write(rb)
                put(_end(rb))
            else:  # the chunk indexes' store: their records, as written
                records.seek(0)
                while block := records.read(1 << 16):
                    put(block)
                records.close()
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode, group_start=start, group_length=self._pos - start
                )
            )

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        stats = Statistics(
            message_count=self.message_count,
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._metadata_indexes),
            chunk_count=self._chunk_count,
            message_start_time=self._t_min or 0,
            message_end_time=self._t_max,
            channel_message_counts=dict(self._counts),
        )
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_index_store)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = self._pos
        for o in offsets:
            o.write(rb)
        put(_end(rb))
        crc = crc32(
            RECORD_HEADER.pack(Opcode.FOOTER, FOOTER_BODY.size)
            + struct.pack("<QQ", summary_start, summary_offset_start),
            crc,
        )
        self._emit(
            Footer(
                summary_start=summary_start,
                summary_offset_start=summary_offset_start,
                summary_crc=crc,
            )
        )
        self._write(MAGIC)
        self._stream.flush()
        self.finished = True
