"""Low-level MCAP scanning shared by the log reader and ``bbs info``.

:func:`scan` finds a file's schemas, channels, metadata and chunks: from the summary section
when the file is whole, else by walking the data section record by record, which also
recovers the complete chunks of a file whose writer died (design §3). :func:`iter_batches`
then decompresses chunks in batches and gives, per channel, the offsets and log times of its
messages in one numpy buffer: from the message index records when the file has them (parsed
with numpy, never message by message), else by walking the chunk's records.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Metadata, MetadataIndex, Schema, Statistics

from bbs_replay.errors import LogError

from .mcapio import (
    CHUNK_HEAD,
    FOOTER_BODY,
    FOOTER_SIZE,
    MAGIC,
    MESSAGE_CHANNEL_AT,
    MESSAGE_DATA_AT,
    MESSAGE_INDEX_ENTRIES_AT,
    MESSAGE_INDEX_HEAD,
    MESSAGE_KEYS,
    MESSAGE_LENGTH_AT,
    MESSAGE_LOG_TIME_AT,
    RECORD_HEADER,
    RECORD_HEADER_SIZE,
)

_HDR = RECORD_HEADER
_PAD = 16  # zero bytes after each batch buffer so 8-byte reads never run off its end


@dataclass
class ChunkRef:
    """Where one chunk's records are in the file, and its message indexes if any."""

    offset: int  # of the chunk record
    length: int  # of the whole chunk record
    compression: str
    uncompressed_size: int
    records_offset: int
    records_length: int
    message_index: dict[int, int] | None = None  # channel id -> file offset


@dataclass
class Scan:
    path: str
    size: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    statistics: Statistics | None = None
    whole: bool = True
    cut_at: int | None = None  # byte offset where a truncated file ends mid-record
    cut_in: str = ""  # what kind of record was cut
    loose: list[tuple[int, int]] = field(default_factory=list)  # unchunked messages: offset, len
    walked: bool = False  # channels came from walking the chunks
    data: Any = None  # the file's bytes (mmap)

    def close(self) -> None:
        if isinstance(self.data, mmap.mmap):
            # a numpy view may still point into it: then the GC closes it
            with contextlib.suppress(BufferError):
                self.data.close()
        self.data = None


def _parse(cls: Any, body: bytes | memoryview) -> Any:
    return cls.read(ReadDataStream(io.BytesIO(bytes(body))))


def open_mcap(path: str | Path) -> Scan:
    """Open ``path`` and check it is an MCAP file; raise :class:`LogError` otherwise."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if p.is_dir():
        raise LogError(f"{p}: is a directory, not a log file")
    if not p.is_file():
        raise LogError(f"{p}: not a regular file (a FIFO or a device?); bbs reads log files")
    size = p.stat().st_size
    if size == 0:
        raise LogError(f"{p}: the file is empty, not an MCAP log")
    try:
        with open(p, "rb") as f:
            head = f.read(8)
            data: Any = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if size else b""
    except OSError as err:
        raise LogError(f"{p}: cannot read: {err.strerror or err}") from err
    if head != MAGIC[: len(head)] or len(head) < 8:
        if isinstance(data, mmap.mmap):
            data.close()
        raise LogError(f"{p}: not an MCAP file (bad magic bytes)")
    return Scan(path=str(p), size=size, data=data)


def scan(path: str | Path) -> Scan:
    s = open_mcap(path)
    try:
        with corrupt_as_log_error(path):
            if not _read_summary(s):
                _walk(s)
    except BaseException:
        s.close()
        raise
    return s


@contextlib.contextmanager
def corrupt_as_log_error(path: str | Path) -> Iterator[None]:
    """Turn a failure to parse a damaged file (bad lengths, bad UTF-8, undecodable protobuf,
    a broken compressed chunk) into one :class:`LogError` naming the file and the fault.
    A truncated file is not damaged: the reader recovers its complete chunks first."""
    try:
        yield
    except LogError:
        raise
    except (MemoryError, RecursionError):
        raise
    except Exception as err:
        raise LogError(f"{path}: damaged MCAP file ({type(err).__name__}: {err})") from err


def _schema_or_channel(s: Scan, opcode: int, body: memoryview) -> bool:
    """Keep a Schema or Channel record; False for any other record."""
    if opcode == Opcode.SCHEMA:
        sc = _parse(Schema, body)
        s.schemas[sc.id] = sc
    elif opcode == Opcode.CHANNEL:
        ch = _parse(Channel, body)
        s.channels[ch.id] = ch
    else:
        return False
    return True


def _read_summary(s: Scan) -> bool:
    """Use the footer and summary section; False if the file has none (or a broken one)."""
    d = s.data
    if s.size < 2 * len(MAGIC) + FOOTER_SIZE or d[s.size - len(MAGIC) : s.size] != MAGIC:
        return False
    fpos = s.size - len(MAGIC) - FOOTER_SIZE
    opcode, length = _HDR.unpack_from(d, fpos)
    if opcode != Opcode.FOOTER or length != FOOTER_BODY.size:
        return False
    summary_start, _offsets_start, _crc = FOOTER_BODY.unpack_from(d, fpos + RECORD_HEADER_SIZE)
    if summary_start == 0 or summary_start >= fpos:
        return False
    pos = summary_start
    chunk_indexes: list[ChunkIndex] = []
    meta_indexes: list[MetadataIndex] = []
    while pos < fpos:
        opcode, length = _HDR.unpack_from(d, pos)
        body = memoryview(d)[pos + RECORD_HEADER_SIZE : pos + RECORD_HEADER_SIZE + length]
        if _schema_or_channel(s, opcode, body):
            pass
        elif opcode == Opcode.CHUNK_INDEX:
            chunk_indexes.append(_parse(ChunkIndex, body))
        elif opcode == Opcode.METADATA_INDEX:
            meta_indexes.append(_parse(MetadataIndex, body))
        elif opcode == Opcode.STATISTICS:
            s.statistics = _parse(Statistics, body)
        body.release()
        pos += RECORD_HEADER_SIZE + length
    if not chunk_indexes and (s.statistics is None or s.statistics.message_count > 0):
        return False  # unchunked, or no chunk index: walk the data section
    for mi in meta_indexes:
        opcode, length = _HDR.unpack_from(d, mi.offset)
        if opcode == Opcode.METADATA:
            at = mi.offset + RECORD_HEADER_SIZE
            md = _parse(Metadata, memoryview(d)[at : at + length])
            s.metadata[md.name] = dict(md.metadata)
    for ci in sorted(chunk_indexes, key=lambda c: c.chunk_start_offset):
        s.chunks.append(_chunk_ref(s, ci.chunk_start_offset, ci.message_index_offsets or None))
    if not s.channels and s.chunks:
        _walk_chunks_for_channels(s)
    return True


def _chunk_ref(s: Scan, offset: int, index: dict[int, int] | None) -> ChunkRef:
    d = s.data
    opcode, length = _HDR.unpack_from(d, offset)
    if opcode != Opcode.CHUNK:
        raise LogError(f"{s.path}: corrupt MCAP: no chunk record at byte {offset}")
    _start, _end, usize, _crc = CHUNK_HEAD.unpack_from(d, offset + RECORD_HEADER_SIZE)
    p = offset + RECORD_HEADER_SIZE + CHUNK_HEAD.size
    (clen,) = struct.unpack_from("<I", d, p)
    compression = bytes(d[p + 4 : p + 4 + clen]).decode()
    p += 4 + clen
    (rlen,) = struct.unpack_from("<Q", d, p)
    return ChunkRef(offset, RECORD_HEADER_SIZE + length, compression, usize, p + 8, rlen, index)


def _walk(s: Scan) -> None:
    """Walk the data section's records; a cut (truncated file) ends the walk."""
    d, size = s.data, s.size
    pos = 8
    s.walked = True
    last: ChunkRef | None = None
    while True:
        if pos + RECORD_HEADER_SIZE > size:
            if pos < size:
                s.whole, s.cut_at, s.cut_in = False, pos, "record header"
            else:
                s.whole, s.cut_at, s.cut_in = False, pos, ""
            break
        opcode, length = _HDR.unpack_from(d, pos)
        end = pos + RECORD_HEADER_SIZE + length
        if opcode > 0x0F or opcode == 0:
            s.whole, s.cut_at, s.cut_in = False, pos, "unreadable record"
            break
        if end > size:
            s.whole, s.cut_at, s.cut_in = False, pos, Opcode(opcode).name.lower().replace("_", " ")
            break
        body = memoryview(d)[pos + RECORD_HEADER_SIZE : end]
        if _schema_or_channel(s, opcode, body):
            pass
        elif opcode == Opcode.METADATA:
            md = _parse(Metadata, body)
            s.metadata[md.name] = dict(md.metadata)
        elif opcode == Opcode.CHUNK:
            last = _chunk_ref(s, pos, None)
            s.chunks.append(last)
        elif opcode == Opcode.MESSAGE:
            s.loose.append((pos, RECORD_HEADER_SIZE + length))
        elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
            body.release()
            break
        body.release()
        pos = end
    _walk_chunks_for_channels(s)


def decompress(s: Scan, c: ChunkRef) -> bytes:
    raw = s.data[c.records_offset : c.records_offset + c.records_length]
    if c.compression == "":
        return bytes(raw)
    try:
        if c.compression == "zstd":
            import zstandard

            return bytes(
                zstandard.ZstdDecompressor().decompress(raw, max_output_size=c.uncompressed_size)
            )
        if c.compression == "lz4":
            import lz4.frame  # type: ignore[import-untyped]

            return bytes(lz4.frame.decompress(raw))
    except Exception as err:  # a damaged chunk: say which one
        raise LogError(f"{s.path}: chunk at byte {c.offset} does not decompress: {err}") from err
    raise LogError(f"{s.path}: chunk compression {c.compression!r} is not supported")


def _walk_records(buf: bytes) -> Iterator[tuple[int, int, int]]:
    """(opcode, offset, total length) of each record in a chunk's records."""
    pos, n = 0, len(buf)
    unpack = _HDR.unpack_from
    while pos + RECORD_HEADER_SIZE <= n:
        opcode, length = unpack(buf, pos)
        yield opcode, pos, RECORD_HEADER_SIZE + length
        pos += RECORD_HEADER_SIZE + length


def _walk_chunks_for_channels(s: Scan) -> None:
    """Schemas and channels that live only inside chunks (no summary, or none repeated)."""
    for c in s.chunks:
        buf = decompress(s, c)
        for opcode, off, ln in _walk_records(buf):
            if opcode == Opcode.SCHEMA:
                sc = _parse(Schema, buf[off + RECORD_HEADER_SIZE : off + ln])
                s.schemas.setdefault(sc.id, sc)
            elif opcode == Opcode.CHANNEL:
                ch = _parse(Channel, buf[off + RECORD_HEADER_SIZE : off + ln])
                s.channels.setdefault(ch.id, ch)


@dataclass
class Batch:
    """Decompressed records of a few chunks, with each channel's messages in it."""

    buf: np.ndarray  # uint8, padded with _PAD zero bytes
    offsets: dict[int, np.ndarray]  # channel id -> record offsets (int64) into buf
    log_times: dict[int, np.ndarray]  # channel id -> log times (uint64)
    raw: bytes


def _index_entries(s: Scan, offset: int) -> tuple[int, np.ndarray]:
    d = s.data
    opcode, _length = _HDR.unpack_from(d, offset)
    if opcode != Opcode.MESSAGE_INDEX:
        raise LogError(f"{s.path}: corrupt MCAP: no message index at byte {offset}")
    channel_id, nbytes = MESSAGE_INDEX_HEAD.unpack_from(d, offset + RECORD_HEADER_SIZE)
    at = offset + MESSAGE_INDEX_ENTRIES_AT
    entries = np.frombuffer(d, dtype="<u8", count=nbytes // 8, offset=at)
    return channel_id, entries.reshape(-1, 2)


def iter_batches(
    s: Scan, channels: set[int] | None = None, batch_bytes: int = 32 << 20
) -> Iterator[Batch]:
    """Chunks decompressed in batches of about ``batch_bytes``; ``channels`` limits which
    channels' offsets are gathered (None: all)."""
    group: list[ChunkRef] = []
    size = 0
    for c in s.chunks:
        group.append(c)
        size += c.uncompressed_size
        if size >= batch_bytes:
            yield _batch(s, group, channels)
            group, size = [], 0
    if group:
        yield _batch(s, group, channels)
    if s.loose:
        yield _loose_batch(s, channels)


def iter_log_times(s: Scan) -> Iterator[tuple[int, np.ndarray]]:
    """``(channel id, log times)`` per chunk and channel, from the message indexes without
    decompressing when the file has them, else by walking the chunks."""
    for c in s.chunks:
        if c.message_index is not None:
            for cid, ioff in c.message_index.items():
                _got, entries = _index_entries(s, ioff)
                yield cid, entries[:, 0]
        else:
            b = _batch(s, [c], None)
            yield from b.log_times.items()
    if s.loose:
        yield from _loose_batch(s, None).log_times.items()


def _batch(s: Scan, group: list[ChunkRef], channels: set[int] | None) -> Batch:
    parts: list[bytes] = []
    offs: dict[int, list[np.ndarray]] = {}
    times: dict[int, list[np.ndarray]] = {}
    base = 0
    for c in group:
        buf = decompress(s, c)
        if c.message_index is not None:
            for cid, ioff in c.message_index.items():
                if channels is not None and cid not in channels:
                    continue
                got, entries = _index_entries(s, ioff)
                if got != cid:
                    raise LogError(f"{s.path}: corrupt MCAP: message index channel mismatch")
                offs.setdefault(cid, []).append(entries[:, 1].astype(np.int64) + base)
                times.setdefault(cid, []).append(entries[:, 0])
        else:
            found: dict[int, list[int]] = {}
            tfound: dict[int, list[int]] = {}
            for opcode, off, _ln in _walk_records(buf):
                if opcode == Opcode.MESSAGE:
                    cid, _seq, t = MESSAGE_KEYS.unpack_from(buf, off + MESSAGE_CHANNEL_AT)
                    if channels is None or cid in channels:
                        found.setdefault(cid, []).append(off + base)
                        tfound.setdefault(cid, []).append(t)
            for cid, lst in found.items():
                offs.setdefault(cid, []).append(np.asarray(lst, dtype=np.int64))
                times.setdefault(cid, []).append(np.asarray(tfound[cid], dtype=np.uint64))
        parts.append(buf)
        base += len(buf)
    parts.append(bytes(_PAD))
    raw = b"".join(parts)
    return _finish_batch(raw, offs, times)


def _loose_batch(s: Scan, channels: set[int] | None) -> Batch:
    parts, offs, times = [], {}, {}  # type: ignore[var-annotated]
    base = 0
    for off, ln in s.loose:
        rec = bytes(s.data[off : off + ln])
        cid, _seq, t = MESSAGE_KEYS.unpack_from(rec, MESSAGE_CHANNEL_AT)
        if channels is None or cid in channels:
            offs.setdefault(cid, []).append(np.asarray([base], dtype=np.int64))
            times.setdefault(cid, []).append(np.asarray([t], dtype=np.uint64))
            parts.append(rec)
            base += ln
    parts.append(bytes(_PAD))
    return _finish_batch(b"".join(parts), offs, times)


def _finish_batch(
    raw: bytes, offs: dict[int, list[np.ndarray]], times: dict[int, list[np.ndarray]]
) -> Batch:
    offsets = {cid: np.concatenate(v) for cid, v in offs.items()}
    log_times = {cid: np.concatenate(times[cid]).astype(np.uint64) for cid in offs}
    return Batch(np.frombuffer(raw, dtype=np.uint8), offsets, log_times, raw)


def message_at(raw: bytes, off: int) -> tuple[int, bytes]:
    """``(log time, data)`` of the Message record at ``raw[off:]``."""
    (length,) = struct.unpack_from("<Q", raw, off + MESSAGE_LENGTH_AT)
    (t,) = struct.unpack_from("<Q", raw, off + MESSAGE_LOG_TIME_AT)
    return int(t), raw[off + MESSAGE_DATA_AT : off + RECORD_HEADER_SIZE + length]


def file_size(path: str | Path) -> int:
    return os.stat(path).st_size
