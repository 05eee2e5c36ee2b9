"""Low-level MCAP scanning shared by the log reader and ``bbs info``.

:func:`scan` finds a file's schemas, channels, metadata and chunks: from the summary section
when the file is whole, else by walking the data section record by record, which also
recovers the complete chunks of a file whose writer died (design §3). :func:`iter_batches`
then decompresses chunks in batches and gives, per channel, the offsets and log times of its
messages in one numpy buffer: from the message index records when the file has them (parsed
with numpy, never message by message), else by walking the chunk's records.

**Every byte checked** (docs/log-format.md, "Integrity"). The footer's summary CRC and the
chunk indexes are checked against the chunks before the summary is used (a summary that fails
is set aside and the data section walked); the data section's CRC, when the writer wrote one,
is checked in one pass (crc32 runs at GB/s) and then vouches for every chunk and index; without
it each chunk's own CRC is checked when it is decompressed. Message indexes are checked against
their chunk (a failing one is set aside and the chunk walked). A damaged chunk is skipped and
named in :attr:`Scan.damage`, the rest is read; a walk that meets bytes that are no record
searches forward for the next chunk whose CRC holds, so damage in the middle loses only the
damaged part; a chunk that repeats an earlier one is skipped.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import os
import struct
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Metadata, MetadataIndex, Schema, Statistics

from bbs_replay.errors import LogError

from .checksum import crc32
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
from .wire import Views

_HDR = RECORD_HEADER
_PAD = 16  # zero bytes after each batch buffer so 8-byte reads never run off its end


def fresh(shape: int | tuple[int, ...], dtype: Any) -> np.ndarray:
    """An uninitialized array in an anonymous mapping of its own, in small pages. Why not
    ``np.empty``: numpy asks for transparent huge pages for every array of 4 MB or more
    (``madvise(MADV_HUGEPAGE)``), and on this machine (a VM: the host backs a fresh 2 MB
    page on first touch) touching them cost 3-11 ms per MB of system time in some hours,
    0.1-0.4 s of a cold ``load()`` that then took 0.5-0.8 s, against 0.5-0.6 ms per MB in
    4 KB pages every time; in other hours huge pages cost 0.2 ms per MB (measured: small
    pages are then 0.03-0.05 s more CPU for a 1.2M-message log). Small pages are never the
    slow case. The memory goes back to the system when the last view of it is dropped."""
    dt = np.dtype(dtype)
    dims = (shape,) if isinstance(shape, int) else tuple(shape)
    n = int(np.prod(dims, dtype=np.int64)) * dt.itemsize
    if n <= 0:
        return np.empty(dims, dtype=dt)
    return np.frombuffer(mmap.mmap(-1, n), dtype=dt).reshape(dims)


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
    crc: int = 0  # of the uncompressed records (0: none written)
    start_time: int = 0
    end_time: int = 0
    bad: str | None = None  # why it is damaged (then it is skipped), once known
    checked: bool = False  # its records were decompressed and checked


@dataclass(frozen=True)
class Damage:
    """One damaged part of a file, skipped: ``check`` is the problem's name
    (docs/log-format.md, "What bbs doctor checks"), ``note`` says what was lost."""

    check: str
    note: str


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
    truncated: bool = False  # the file ends before its footer: a recovered file
    verified: bool = False  # the data section's CRC holds: every chunk and index is as written
    damage: list[Damage] = field(default_factory=list)
    _seen: dict[tuple[int, ...], int] = field(default_factory=dict)  # chunk key -> index

    def damaged(self, check: str, note: str) -> None:
        self.damage.append(Damage(check, f"{note}"))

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
                _reset(s)
                _walk(s)
    except BaseException:
        s.close()
        raise
    return s


def _reset(s: Scan) -> None:
    """Forget what a summary that did not hold said (its damage note stays)."""
    s.schemas.clear()
    s.channels.clear()
    s.metadata.clear()
    s.chunks.clear()
    s.statistics = None
    s._seen.clear()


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


class _BadError(Exception):
    """A record or a summary that does not hold; the message says why."""


def _read_summary(s: Scan) -> bool:
    """Use the footer and summary section; False if the file has none, or one that does not
    hold (its CRC, a record that does not parse, a chunk index that disagrees with its chunk:
    then a ``summary`` damage note, and the caller walks the data section)."""
    d = s.data
    if s.size < 2 * len(MAGIC) + FOOTER_SIZE or d[s.size - len(MAGIC) : s.size] != MAGIC:
        return False
    fpos = s.size - len(MAGIC) - FOOTER_SIZE
    opcode, length = _HDR.unpack_from(d, fpos)
    if opcode != Opcode.FOOTER or length != FOOTER_BODY.size:
        return False
    summary_start, _offsets_start, crc = FOOTER_BODY.unpack_from(d, fpos + RECORD_HEADER_SIZE)
    if summary_start == 0:
        return False
    try:
        if not len(MAGIC) < summary_start <= fpos:
            raise _BadError(f"the footer's summary start {summary_start} is outside the file")
        if crc and crc32(d[summary_start : fpos + FOOTER_SIZE - 4]) != crc:
            raise _BadError("its CRC does not match")
        job = _data_crc_job(s, summary_start - _DATA_END_SIZE)
        try:
            _summary_records(s, summary_start, fpos, job)
        finally:
            if job is not None:
                job.result()  # done (it holds a view of the mapped file)
    except _UnchunkedError:
        return False
    except (_BadError, ValueError, struct.error, EOFError, UnicodeDecodeError) as err:
        s.damaged("summary", f"the summary section is damaged ({err}); the data section was "
                  "walked instead")  # fmt: skip
        return False
    return True


def _summary_records(
    s: Scan, summary_start: int, fpos: int, data_crc: Future[bool] | None = None
) -> None:
    """The summary's records, checked against the data section; ``data_crc``: the data
    section's CRC check, running (see :func:`_data_crc_job`)."""
    d = s.data
    pos = summary_start
    chunk_indexes: list[ChunkIndex] = []
    meta_indexes: list[MetadataIndex] = []
    while pos < fpos:
        opcode, length = _HDR.unpack_from(d, pos)
        if pos + RECORD_HEADER_SIZE + length > fpos:
            raise _BadError(f"a record at byte {pos} runs past the footer")
        body = memoryview(d)[pos + RECORD_HEADER_SIZE : pos + RECORD_HEADER_SIZE + length]
        if _schema_or_channel(s, opcode, body):
            pass
        elif opcode == Opcode.CHUNK_INDEX:
            chunk_indexes.append(_chunk_index(body))
        elif opcode == Opcode.METADATA_INDEX:
            meta_indexes.append(_parse(MetadataIndex, body))
        elif opcode == Opcode.STATISTICS:
            s.statistics = _parse(Statistics, body)
        body.release()
        pos += RECORD_HEADER_SIZE + length
    if not chunk_indexes and (s.statistics is None or s.statistics.message_count > 0):
        raise _UnchunkedError
    data_end = summary_start
    for mi in meta_indexes:
        if not 0 < mi.offset < data_end:
            raise _BadError(f"a metadata index points at byte {mi.offset}, outside the data")
        opcode, length = _HDR.unpack_from(d, mi.offset)
        if opcode != Opcode.METADATA or mi.offset + RECORD_HEADER_SIZE + length > data_end:
            raise _BadError(f"a metadata index points at byte {mi.offset}, where there is none")
        at = mi.offset + RECORD_HEADER_SIZE
        md = _parse(Metadata, memoryview(d)[at : at + length])
        s.metadata[md.name] = dict(md.metadata)
    ordered = sorted(chunk_indexes, key=lambda c: c.chunk_start_offset)
    placed = _indexes_placed(d, ordered, data_end)
    for ci in ordered:
        if not 0 < ci.chunk_start_offset < data_end:
            raise _BadError(f"a chunk index points at byte {ci.chunk_start_offset}, outside "
                            "the data")  # fmt: skip
        c = _chunk_ref(s, ci.chunk_start_offset, ci.message_index_offsets or None, data_end)
        if (c.length, c.compression, c.uncompressed_size, c.start_time, c.end_time) != (
            ci.chunk_length, ci.compression, ci.uncompressed_size, ci.message_start_time,
            ci.message_end_time,
        ):  # fmt: skip
            raise _BadError(f"the chunk index of the chunk at byte {c.offset} disagrees with it")
        for ioff in () if placed else (c.message_index or {}).values():
            if not c.offset + c.length <= ioff < data_end:
                raise _BadError(f"a message index of the chunk at byte {c.offset} is misplaced")
            if _HDR.unpack_from(d, ioff)[0] != Opcode.MESSAGE_INDEX:
                raise _BadError(f"no message index at byte {ioff}")
        _add_chunk(s, c)
    if data_crc is not None:
        _judge_data_crc(s, data_crc.result())
    if not s.channels and s.chunks:
        _walk_chunks_for_channels(s)


def _indexes_placed(d: Any, chunk_indexes: list[ChunkIndex], data_end: int) -> bool:
    """Whether every message index offset of ``chunk_indexes`` is after its chunk (as the
    chunk index gives its length) and before ``data_end``, at a message index record. Why:
    the same check one offset at a time was 14,000 ``struct`` calls for the benchmark log's
    1000 chunks (0.01 s before the first batch could start); when this holds, the per-chunk
    loop skips it, and when it does not, the loop checks each offset as before and says
    which one is wrong, in the same order, so the notes are the same."""
    ioffs = [o for ci in chunk_indexes for o in (ci.message_index_offsets or {}).values()]
    if not ioffs:
        return True
    counts = [len(ci.message_index_offsets or ()) for ci in chunk_indexes]
    try:  # (offsets past 2**63: the loop says what is wrong)
        ends = np.repeat(np.array([ci.chunk_start_offset + ci.chunk_length
                                   for ci in chunk_indexes], dtype=np.int64), counts)  # fmt: skip
        at = np.array(ioffs, dtype=np.int64)
    except (OverflowError, ValueError):
        return False
    if not ((ends <= at) & (at < data_end)).all():
        return False
    return bool((np.frombuffer(d, dtype=np.uint8)[at] == Opcode.MESSAGE_INDEX).all())


_CHUNK_INDEX_HEAD = struct.Struct("<QQQQI")
_OFFSET_ENTRY = struct.Struct("<HQ")


def _chunk_index(body: memoryview) -> ChunkIndex:
    """A ChunkIndex record parsed with ``struct``. Why not ``mcap``'s own parser: it reads
    field by field through a stream (about 40 µs a record, 0.05 s of a 1000-chunk file's
    load()); this is the same fields in the same order, and raises on a record that does not
    parse (``struct.error``, ``ValueError``), which the caller takes as a damaged summary."""
    start_t, end_t, offset, length, map_len = _CHUNK_INDEX_HEAD.unpack_from(body, 0)
    p = _CHUNK_INDEX_HEAD.size
    if map_len % _OFFSET_ENTRY.size or p + map_len > len(body):
        raise ValueError("a chunk index's message index offsets do not parse")
    offsets = dict(_OFFSET_ENTRY.iter_unpack(body[p : p + map_len]))
    p += map_len
    index_length, clen = struct.unpack_from("<QI", body, p)
    p += 12
    if p + clen + 16 > len(body):
        raise ValueError("a chunk index's compression does not parse")
    compression = bytes(body[p : p + clen]).decode()
    compressed, uncompressed = struct.unpack_from("<QQ", body, p + clen)
    return ChunkIndex(
        message_start_time=start_t, message_end_time=end_t, chunk_start_offset=offset,
        chunk_length=length, message_index_offsets=offsets, message_index_length=index_length,
        compression=compression, compressed_size=compressed, uncompressed_size=uncompressed,
    )  # fmt: skip


class _UnchunkedError(_BadError):
    """No chunk index (an unchunked file): walk the data section, no damage."""


_DATA_END_SIZE = RECORD_HEADER_SIZE + 4


def _data_crc(s: Scan, at: int) -> int | None:
    """The data-section CRC of the DataEnd record at ``at`` (``None``: no such record, or a
    CRC of 0, none written)."""
    d = s.data
    if at < len(MAGIC) or at + _DATA_END_SIZE > s.size:
        return None
    opcode, length = _HDR.unpack_from(d, at)
    if opcode != Opcode.DATA_END or length < 4:
        return None
    (crc,) = struct.unpack_from("<I", d, at + RECORD_HEADER_SIZE)
    return int(crc) or None


def _crc_holds(d: Any, at: int, crc: int) -> bool:
    """Whether the CRC of ``d[:at]`` is ``crc``; the pages read are let go (see _release)."""
    with memoryview(d) as view, view[:at] as section:  # no copy of the file
        holds = crc32(section) == crc
    if isinstance(d, mmap.mmap) and hasattr(mmap, "MADV_DONTNEED"):
        with contextlib.suppress(OSError, ValueError):
            d.madvise(mmap.MADV_DONTNEED, 0, at // mmap.PAGESIZE * mmap.PAGESIZE)
    return holds


def _data_crc_job(s: Scan, at: int) -> Future[bool] | None:
    """The data section's CRC check (:func:`_check_data_crc`), started on a worker thread.
    Why: ``crc32`` releases the GIL, and over the whole data section (0.02 s for the
    45 MB benchmark log) it ran on the calling thread after the summary was parsed; this
    way it runs while the summary is parsed. The verdict is judged where it was, after the
    chunk indexes (:func:`_judge_data_crc`), so notes and results are the same."""
    crc = _data_crc(s, at)
    return None if crc is None else _pool().submit(_crc_holds, s.data, at, crc)


def _check_data_crc(s: Scan, at: int) -> None:
    """Check the DataEnd record's data-section CRC (when it is not 0): it vouches for every
    byte before it, so chunks need no CRC check of their own."""
    crc = _data_crc(s, at)
    if crc is not None:
        _judge_data_crc(s, _crc_holds(s.data, at, crc))


def _judge_data_crc(s: Scan, holds: bool) -> None:
    if holds and not s.damage:
        s.verified = True
    elif not holds:
        s.damaged("data_crc", "the data section's CRC does not match: some bytes changed "
                  "since it was written (each chunk's own CRC was checked)")  # fmt: skip


def _chunk_ref(
    s: Scan, offset: int, index: dict[int, int] | None, limit: int | None = None
) -> ChunkRef:
    """The chunk record at ``offset``, its header parsed and checked for consistency
    (:class:`_BadError` if it is no chunk or its lengths do not add up)."""
    d = s.data
    limit = s.size if limit is None else limit
    opcode, length = _HDR.unpack_from(d, offset)
    if opcode != Opcode.CHUNK:
        raise _BadError(f"no chunk record at byte {offset}")
    end = offset + RECORD_HEADER_SIZE + length
    if end > limit:
        raise _BadError(f"the chunk at byte {offset} runs past byte {limit}")
    start_t, end_t, usize, crc = CHUNK_HEAD.unpack_from(d, offset + RECORD_HEADER_SIZE)
    p = offset + RECORD_HEADER_SIZE + CHUNK_HEAD.size
    (clen,) = struct.unpack_from("<I", d, p)
    if clen > 8:
        raise _BadError(f"the chunk at byte {offset} names no known compression")
    compression = bytes(d[p + 4 : p + 4 + clen]).decode()
    p += 4 + clen
    (rlen,) = struct.unpack_from("<Q", d, p)
    if p + 8 + rlen != end or compression not in ("", "zstd", "lz4"):
        raise _BadError(f"the chunk at byte {offset} has inconsistent lengths or compression")
    return ChunkRef(offset, RECORD_HEADER_SIZE + length, compression, usize, p + 8, rlen,
                    index, crc, start_t, end_t)  # fmt: skip


def _add_chunk(s: Scan, c: ChunkRef) -> None:
    """Keep ``c``, unless it repeats an earlier chunk byte for byte (a duplicated region)."""
    key = (c.crc, c.start_time, c.end_time, c.uncompressed_size, c.records_length)
    if c.crc and key in s._seen:
        k = s._seen[key]
        old = s.chunks[k]
        if _records(s, old, quiet=True) is None and _records(s, c, quiet=True) is not None:
            s.chunks[k] = c  # the earlier copy is damaged, this one holds: read this one
            s.damaged("chunk_duplicate", f"the chunk at byte {c.offset} repeats the damaged "
                      f"one at byte {old.offset}, and holds: read instead of it")  # fmt: skip
            return
        s.damaged("chunk_duplicate", f"the chunk at byte {c.offset} repeats the one at byte "
                  f"{old.offset}: skipped")  # fmt: skip
        return
    s._seen[key] = len(s.chunks)
    s.chunks.append(c)


def _walk(s: Scan) -> None:
    """Walk the data section's records. A cut (truncated file) ends the walk; bytes that are
    no record in the middle are skipped up to the next chunk whose CRC holds."""
    d, size = s.data, s.size
    pos = 8
    s.walked = True
    while True:
        if pos + RECORD_HEADER_SIZE > size:
            s.whole, s.truncated, s.cut_at = False, True, pos
            s.cut_in = "record header" if pos < size else ""
            break
        opcode, length = _HDR.unpack_from(d, pos)
        end = pos + RECORD_HEADER_SIZE + length
        if opcode > 0x0F or opcode == 0 or end > size:
            nxt = _resync(s, pos + 1)
            if nxt is None:  # nothing readable after: the file was cut here
                s.whole, s.truncated, s.cut_at = False, True, pos
                s.cut_in = ("unreadable record" if opcode > 0x0F or opcode == 0
                            else Opcode(opcode).name.lower().replace("_", " "))  # fmt: skip
                break
            s.damaged("unreadable", f"bytes {pos} to {nxt} are no record: skipped")
            pos = nxt
            continue
        body = memoryview(d)[pos + RECORD_HEADER_SIZE : end]
        try:
            if _schema_or_channel(s, opcode, body):
                pass
            elif opcode == Opcode.METADATA:
                md = _parse(Metadata, body)
                s.metadata[md.name] = dict(md.metadata)
            elif opcode == Opcode.CHUNK:
                c = _chunk_ref(s, pos, None)
                if _records(s, c, quiet=True) is None:  # do not trust its length: resync
                    raise _BadError("its records do not hold")
                _add_chunk(s, c)
            elif opcode == Opcode.MESSAGE:
                s.loose.append((pos, RECORD_HEADER_SIZE + length))
            elif opcode == Opcode.DATA_END:
                body.release()
                _check_data_crc(s, pos)
                if not _footer_follows(s, end):  # the summary was cut: a recovered file
                    s.whole, s.truncated, s.cut_at, s.cut_in = False, True, end, "summary"
                break
            elif opcode == Opcode.FOOTER:
                body.release()
                break
        except (_BadError, ValueError, struct.error, EOFError, UnicodeDecodeError) as err:
            body.release()
            nxt = _resync(s, pos + 1)
            what = Opcode(opcode).name.lower().replace("_", " ")
            if opcode == Opcode.CHUNK:
                with contextlib.suppress(_BadError, ValueError, struct.error):
                    c = _chunk_ref(s, pos, None)
                    s.damaged("chunk_damaged", _chunk_note(s, c, str(err)))
                    what = ""
            if what:
                s.damaged("unreadable", f"the {what} record at byte {pos} does not parse "
                          f"({err}): skipped")  # fmt: skip
            if nxt is None:
                s.whole, s.truncated, s.cut_at, s.cut_in = False, True, pos, "damaged record"
                break
            pos = nxt
            continue
        body.release()
        pos = end
    _walk_chunks_for_channels(s)


def _footer_follows(s: Scan, pos: int) -> bool:
    """Whether the file, after the DataEnd at ``pos``, ends in a footer and the magic."""
    d = s.data
    return s.size >= pos + FOOTER_SIZE + len(MAGIC) and d[s.size - len(MAGIC) :] == MAGIC and (
        _HDR.unpack_from(d, s.size - len(MAGIC) - FOOTER_SIZE)[0] == Opcode.FOOTER
    )


def _resync(s: Scan, pos: int) -> int | None:
    """The offset of the next chunk or metadata record after ``pos`` that holds (a chunk
    whose CRC matches its records; metadata that parses), or ``None``."""
    d, size = s.data, s.size
    while True:
        nxt = min((i for i in (d.find(b"\x06", pos), d.find(b"\x0c", pos)) if i >= 0),
                  default=-1)  # fmt: skip
        if nxt < 0 or nxt + RECORD_HEADER_SIZE > size:
            return None
        pos = nxt + 1
        opcode, length = _HDR.unpack_from(d, nxt)
        if nxt + RECORD_HEADER_SIZE + length > size or length < 4:
            continue
        try:
            if opcode == Opcode.CHUNK:
                c = _chunk_ref(s, nxt, None)
                if c.crc and _records(s, c, quiet=True) is not None:
                    return nxt
            else:
                body = d[nxt + RECORD_HEADER_SIZE : nxt + RECORD_HEADER_SIZE + length]
                md = _parse(Metadata, body)
                if md.name.startswith("bbs."):
                    return nxt
        except (_BadError, ValueError, struct.error, EOFError, UnicodeDecodeError, LogError):
            continue


def _records(s: Scan, c: ChunkRef, *, quiet: bool = False) -> bytes | None:
    """``c``'s records, decompressed and checked (size, CRC unless the data section's CRC
    vouches for them, records that tile the chunk); ``None`` when it is damaged, which is
    noted once (unless ``quiet``) and the chunk then skipped everywhere."""
    if c.bad is not None:
        return None
    raw = s.data[c.records_offset : c.records_offset + c.records_length]
    why = None
    buf = b""
    try:
        if c.compression == "":
            buf = bytes(raw)
        elif c.compression == "zstd":
            import zstandard

            buf = bytes(
                zstandard.ZstdDecompressor().decompress(raw, max_output_size=c.uncompressed_size)
            )
        else:
            import lz4.frame  # type: ignore[import-untyped]

            buf = bytes(lz4.frame.decompress(raw))
    except Exception as err:
        why = f"it does not decompress: {err}"
    if why is None and len(buf) != c.uncompressed_size:
        why = f"{len(buf)} bytes decompressed, {c.uncompressed_size} declared"
    if why is None and not c.checked and not (s.verified and not quiet):
        if c.crc and crc32(buf) != c.crc:
            why = "CRC mismatch"
        elif not c.crc and not _tiles(buf):  # no CRC: at least its structure must hold
            why = "its records do not add up to its length"
    if why is not None:
        if not quiet:
            c.bad = why
            s.damaged("chunk_crc" if why == "CRC mismatch" else "chunk_damaged",
                      _chunk_note(s, c, why))  # fmt: skip
        return None
    if not quiet:
        c.checked = True
    return buf


def _tiles(buf: bytes) -> bool:
    """Whether ``buf`` is a whole number of records with known opcodes."""
    pos, n = 0, len(buf)
    unpack = _HDR.unpack_from
    while pos + RECORD_HEADER_SIZE <= n:
        opcode, length = unpack(buf, pos)
        if opcode == 0 or opcode > 0x0F:
            return False
        pos += RECORD_HEADER_SIZE + length
    return pos == n


def _chunk_note(s: Scan, c: ChunkRef, why: str) -> str:
    k = next((i for i, x in enumerate(s.chunks) if x is c), len(s.chunks))
    what = "its messages"
    if c.message_index:
        n, topics = 0, []
        for cid, ioff in c.message_index.items():
            with contextlib.suppress(Exception):
                _got, entries = _index_entries(s, ioff)
                n += len(entries)
                ch = s.channels.get(cid)
                topics.append(ch.topic if ch is not None else f"channel {cid}")
        shown = ", ".join(sorted(topics)[:6]) + (", ..." if len(topics) > 6 else "")
        what = f"{n} messages of {shown}"
    return (f"chunk {k} at byte {c.offset} is damaged ({why}): skipped {what} from log time "
            f"{c.start_time} to {c.end_time} ns")  # fmt: skip


def decompress(s: Scan, c: ChunkRef) -> bytes:
    """``c``'s records, checked (a :class:`LogError` naming the chunk if it is damaged)."""
    buf = _records(s, c)
    if buf is None:
        raise LogError(f"{s.path}: chunk at byte {c.offset} is damaged ({c.bad})")
    return buf


def _walk_records(buf: bytes | memoryview) -> Iterator[tuple[int, int, int]]:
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
        buf = _records(s, c)
        if buf is None:
            continue
        for opcode, off, ln in _walk_records(buf):
            try:
                if opcode == Opcode.SCHEMA:
                    sc = _parse(Schema, buf[off + RECORD_HEADER_SIZE : off + ln])
                    s.schemas.setdefault(sc.id, sc)
                elif opcode == Opcode.CHANNEL:
                    ch = _parse(Channel, buf[off + RECORD_HEADER_SIZE : off + ln])
                    s.channels.setdefault(ch.id, ch)
            except (ValueError, struct.error, EOFError, UnicodeDecodeError) as err:
                s.damaged("unreadable", f"a schema or channel record in the chunk at byte "
                          f"{c.offset} does not parse ({err})")  # fmt: skip


@dataclass
class Batch:
    """Decompressed records of a few chunks, with each channel's messages in it."""

    buf: np.ndarray  # uint8, padded with _PAD zero bytes
    offsets: dict[int, np.ndarray]  # channel id -> record offsets (int64) into buf
    log_times: dict[int, np.ndarray]  # channel id -> log times (uint64)
    raw: bytes | memoryview  # the same bytes as ``buf``
    #: every listed channel's record offsets and channels in file order, when known
    order: tuple[np.ndarray, np.ndarray] | None = None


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
    s: Scan, channels: set[int] | None = None, batch_bytes: int = 8 << 20, *,
    reuse: bool = False,
) -> Iterator[Batch]:  # fmt: skip
    """Chunks decompressed in batches of about ``batch_bytes``; ``channels`` limits which
    channels' offsets are gathered (None: all). While the caller reads a batch, the next
    one is being decompressed by the worker threads (so two batches' buffers at most).
    Why 8 MB: against 16 MB, as fast on the benchmark log (0.273-0.283 s either way) and
    16 MB less at ``load()``'s peak, which with the names built batch by batch came during
    the loop (two buffers beside the strings so far), 3.3x the frames before, 3.0x now.

    ``reuse``: the caller keeps nothing of a batch (no view of its buffer) once it asks for
    the next one, so batch ``k + 2`` is decompressed into batch ``k``'s buffer. Why: fresh
    pages cost a page fault each (about 4,000 per 16 MB batch, 0.01 s); two buffers are
    touched once."""
    groups: list[list[ChunkRef]] = [[]]
    size = 0
    for c in s.chunks:
        groups[-1].append(c)
        size += c.uncompressed_size
        if size >= batch_bytes:
            groups.append([])
            size = 0
    groups = [g for g in groups if g]
    pool = [np.zeros(0, np.uint8), np.zeros(0, np.uint8)] if reuse else None
    pending = _start(s, groups[0], pool, 0, channels) if groups else None
    for k, group in enumerate(groups):
        current = pending
        # batch k - 1's buffer: the caller let it go when it asked for batch k
        pending = (_start(s, groups[k + 1], pool, (k + 1) % 2, channels)
                   if k + 1 < len(groups) else None)  # fmt: skip
        if pending is None and pool is not None:
            pool[(k + 1) % 2] = np.zeros(0, np.uint8)  # the last batch: the other goes
        yield _batch(s, group, channels, current)
    if s.loose:
        yield _loose_batch(s, channels)


def iter_log_times(s: Scan) -> Iterator[tuple[int, np.ndarray]]:
    """``(channel id, log times)`` per chunk and channel, from the message indexes without
    decompressing when the data section's CRC vouches for them, else from the checked
    chunks (a damaged chunk counts nothing)."""
    for c in s.chunks:
        if c.message_index is not None and s.verified:
            for cid, ioff in c.message_index.items():
                _got, entries = _index_entries(s, ioff)
                yield cid, entries[:, 0]
        else:
            b = _batch(s, [c], None)
            yield from b.log_times.items()
    if s.loose:
        yield from _loose_batch(s, None).log_times.items()


def _indexed(s: Scan, c: ChunkRef, buf: bytes) -> dict[int, np.ndarray] | None:
    """The chunk's message indexes, ``{channel: entries (log time, offset)}``, checked
    against its records: every entry points at a message record of that channel and log
    time, and the indexed messages are all of the chunk's messages. ``None`` (and a
    ``message_index`` note) when they disagree: the caller walks the chunk instead."""
    assert c.message_index is not None
    n = len(buf)
    out: dict[int, np.ndarray] = {}
    try:
        for cid, ioff in c.message_index.items():
            got, entries = _index_entries(s, ioff)
            if got != cid:
                raise _BadError(f"the index at byte {ioff} is for channel {got}, not {cid}")
            out[cid] = entries
        offs = np.concatenate([e[:, 1] for e in out.values()]) if out else np.zeros(0, "<u8")
        times = np.concatenate([e[:, 0] for e in out.values()]) if out else offs
        cids = np.concatenate([np.full(len(e), cid) for cid, e in out.items()]) if out else offs
        if offs.size:
            if int(offs.max()) + MESSAGE_DATA_AT > n:
                raise _BadError("an entry points past the chunk's end")
            v = Views.of(np.frombuffer(buf + bytes(8), dtype=np.uint8))  # unaligned reads
            o = offs.astype(np.int64)
            op = v.u8[o]
            length = v.u64[o + MESSAGE_LENGTH_AT].astype(np.int64)
            ch = v.u32[o + MESSAGE_CHANNEL_AT] & 0xFFFF
            lt = v.u64[o + MESSAGE_LOG_TIME_AT]
            if (op != Opcode.MESSAGE).any() or (ch != cids).any() or (lt != times).any():
                raise _BadError("an entry points at no message of its channel and time")
            order = np.argsort(o, kind="stable")
            start, end = o[order], (o + RECORD_HEADER_SIZE + length)[order]
            if (length < MESSAGE_DATA_AT - RECORD_HEADER_SIZE).any() or (end > n).any() or (
                start[1:] < end[:-1]
            ).any():
                raise _BadError("entries overlap or run past the chunk's end")
            holes = np.flatnonzero(start[1:] > end[:-1])
            gaps = [(0, int(start[0]))] + [
                (int(end[i]), int(start[i + 1])) for i in holes.tolist()
            ] + [(int(end[-1]), n)]  # fmt: skip
        else:
            gaps = [(0, n)]
        for a, b in gaps:  # between indexed messages only other records (schemas, channels)
            for opcode, off, ln_ in _walk_records(buf[a:b]):
                if opcode == Opcode.MESSAGE or off + ln_ > b - a:
                    raise _BadError("a message of the chunk is not indexed")
    except (_BadError, LogError, ValueError, struct.error) as err:
        s.damaged("message_index", f"the message index of the chunk at byte {c.offset} "
                  f"disagrees with it ({err}): the chunk was walked instead")  # fmt: skip
        c.message_index = None
        return None
    return out


def _trusted(s: Scan, c: ChunkRef) -> dict[int, np.ndarray]:
    assert c.message_index is not None
    out = {}
    for cid, ioff in c.message_index.items():
        got, entries = _index_entries(s, ioff)
        if got != cid:
            raise LogError(f"{s.path}: corrupt MCAP: message index channel mismatch")
        out[cid] = entries
    return out


# -- parallel batch assembly -----------------------------------------------------------------
# Why a hand-written path: the plain loop below decompresses one chunk after another on one
# core and then joins the chunks into one buffer (a second copy of the whole batch, of cold
# memory, which cost more than the decompression itself: 0.2 s of a 0.9 s load()). Here each
# worker thread decompresses a contiguous run of the batch's chunks (zstandard and crc32
# release the GIL) and copies each one, still hot in cache, straight into its slot of one
# preallocated buffer; the CRCs are computed in the same threads. Everything that may note
# damage (CRC mismatch, a wrong size, message index checks) is then judged in the calling
# thread in chunk order, so notes and results are the same as the plain loop's; a group with
# any chunk that does not hold takes the plain loop, which skips and names it.

_POOL: ThreadPoolExecutor | None = None
_WORKERS = max(1, min(8, os.cpu_count() or 1))


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=_WORKERS, thread_name_prefix="bbs-chunks")
    return _POOL


def _fill(
    s: Scan, run: list[tuple[ChunkRef, int]], out: np.ndarray, want_crc: bool
) -> list[tuple[int, int]]:
    """Decompress each chunk of ``run`` into ``out`` at its slot; per chunk its decompressed
    length and CRC (0 when not wanted). Pure: no damage is noted here."""
    import zstandard

    dctx = zstandard.ZstdDecompressor()
    res = []
    with memoryview(s.data) as data, memoryview(out) as dest:  # type: ignore[arg-type]
        for c, at in run:
            size = c.uncompressed_size
            with data[c.records_offset : c.records_offset + c.records_length] as raw, dest[
                at : at + size
            ] as slot:  # fmt: skip
                if c.compression == "zstd":
                    n = _decompress_into(dctx, raw, slot)
                elif len(raw) == size:
                    slot[:] = raw
                    n = size
                else:
                    n = -1
                if n != size:
                    res.append((-1, 0))
                    continue
                res.append((n, crc32(slot) if want_crc and c.crc else 0))
    return res


_ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


def _zstd_frame_end(raw: memoryview) -> int:
    """Where the zstd frame at the start of ``raw`` ends, by its header and its blocks'
    headers (RFC 8878: a 3-byte header per block, its last-block bit, then the checksum's 4
    bytes when the header announces one); -1 when it is no zstd frame (a skippable one
    included) or does not end within ``raw``. Why by hand: python-zstandard's stream reader
    gives no sign of a frame that stops short (no last block, its checksum missing) once
    the declared bytes are out, and it exposes no ``ZSTD_findFrameCompressedSize``."""
    import zstandard

    if bytes(raw[:4]) != _ZSTD_MAGIC:
        return -1
    p = zstandard.frame_header_size(raw)
    checksum = 4 if raw[4] & 0x04 else 0
    n = len(raw)
    while p + 3 <= n:
        head = raw[p] | (raw[p + 1] << 8) | (raw[p + 2] << 16)
        kind, size = (head >> 1) & 3, head >> 3
        if kind == 3:  # reserved
            return -1
        p += 3 + (1 if kind == 1 else size)  # an RLE block holds one byte
        if head & 1:  # the last block
            p += checksum
            return p if p <= n else -1
    return -1


def _decompress_into(dctx: Any, raw: memoryview, slot: memoryview) -> int:
    """Decompress the zstd frame ``raw`` straight into ``slot``: its length when the frame
    declares and holds exactly ``len(slot)`` bytes and ends cleanly, else -1 (the caller
    then leaves the batch to :func:`_records`, which names any damage). Why not
    ``dctx.decompress``: it returns a new bytes object, which was then copied into the
    batch buffer (0.04 s of a 1.2M-message load(), cold memory both ways), and the
    compressed bytes were copied out of the mapped file first. It accepts no more than
    :func:`_records` does: a first frame of exactly the declared size whose blocks and
    checksum are all there (:func:`_zstd_frame_end`) and which zstd decodes to its end
    (the checksum checked); anything after it, another frame or other bytes, is left to
    ``_records``; a frame that does not say its size is decompressed as there, then
    copied."""
    import zstandard

    size = len(slot)
    try:
        declared = zstandard.get_frame_parameters(raw).content_size
        if declared == zstandard.CONTENTSIZE_UNKNOWN:
            buf = dctx.decompress(raw, max_output_size=size)
            if len(buf) != size:
                return -1
            slot[:] = buf
            return size
        end = _zstd_frame_end(raw)
        if declared != size or end < 0:
            return -1
        with dctx.stream_reader(raw[:end], read_size=end + 1, read_across_frames=False) as r:
            n = 0
            while n < size:
                k = r.readinto(slot[n:])
                if not k:
                    return -1
                n += k
            return n if not r.read(1) else -1  # the frame's end (and checksum) read
    except Exception:
        return -1


@dataclass
class _Pending:
    """A group's decompression, started on the worker threads."""

    group: list[ChunkRef]
    slots: list[tuple[ChunkRef, int]]
    out: np.ndarray
    want_crc: bool
    parts: list[Future[list[tuple[int, int]]]]
    #: the message index pass (:func:`_index_pass`), started with the decompression when
    #: the data section's CRC vouches for the indexes
    index: Future[tuple[Any, ...]] | None = None
    channels: set[int] | None = None


def _start(s: Scan, group: list[ChunkRef], pool: list[np.ndarray] | None = None,
           slot: int = 0, channels: set[int] | None = None) -> _Pending | None:  # fmt: skip
    """Start decompressing ``group`` on the worker threads (``None`` when a chunk needs the
    plain loop), and, when the data section's CRC vouches for its message indexes, reading
    them (for ``channels``). Pure, like :func:`_fill`: nothing is judged until
    :func:`_batch_parallel`. ``pool``: buffers to reuse (``pool[slot]``, replaced when too
    small)."""
    if any(c.bad is not None or c.compression not in ("", "zstd") for c in group):
        return None
    want_crc = not s.verified
    if want_crc and any(not c.crc and not c.checked for c in group):
        return None  # no CRC: its structure is walked, in the plain loop
    slots, base = [], 0
    for c in group:
        slots.append((c, base))
        base += c.uncompressed_size
    if pool is None:
        out = fresh(base + _PAD, np.uint8)
    else:
        if pool[slot].size < base + _PAD:
            pool[slot] = fresh(-(-(base + _PAD) // (1 << 20)) << 20, np.uint8)  # whole MiBs
        out = pool[slot][: base + _PAD]
    out[base:] = 0
    k = min(_WORKERS, len(slots))
    step = -(-len(slots) // k)
    runs = [slots[i : i + step] for i in range(0, len(slots), step)]
    parts = [_pool().submit(_fill, s, r, out, want_crc) for r in runs]
    index = None
    if _vouched(s, group):
        # on a worker, after the decompression: it needs only the file. On the calling
        # thread it was 0.04 s of the benchmark log's load() while the workers, one batch
        # ahead, waited; the caller takes it back when no worker has begun it (the first
        # batch, which the caller would otherwise wait for idle)
        index = _pool().submit(_index_pass, s, slots, channels, base)
    return _Pending(group, slots, out, want_crc, parts, index, channels)


def _vouched(s: Scan, group: list[ChunkRef]) -> bool:
    """Whether the data section's CRC vouches for the message indexes of ``group``'s chunks
    (then one compiled pass reads them: :func:`_index_pass`)."""
    return s.verified and all(c.message_index is not None for c in group)


def _batch_parallel(
    s: Scan, group: list[ChunkRef], channels: set[int] | None, pending: _Pending | None = None
) -> Batch | None:
    """The batch, built by worker threads (``pending``: already started); ``None`` when a
    chunk needs the plain loop."""
    if pending is None or pending.group is not group or pending.channels != channels:
        pending = _start(s, group, channels=channels)
    if pending is None:
        return None
    slots, out, want_crc = pending.slots, pending.out, pending.want_crc
    trusted = _vouched(s, group)
    read = None
    if pending.index is not None and not pending.index.cancel():
        read = pending.index.result()
    elif trusted:  # not begun (or not started): here, while the workers decompress
        read = _index_pass(s, slots, channels, out.size - _PAD)
    got = [r for part in pending.parts for r in part.result()]
    for (c, _at), (n, crc) in zip(slots, got, strict=True):
        if n < 0 or (want_crc and not c.checked and c.crc and crc != c.crc):
            return None  # the plain loop names the damage
    if trusted:
        assert read is not None
        return _trusted_batch(s, slots, out, read)
    offs: dict[int, list[np.ndarray]] = {}
    times: dict[int, list[np.ndarray]] = {}
    view = memoryview(out)  # type: ignore[arg-type]
    for c, at in slots:
        c.checked = True
        index = None
        if c.message_index is not None:
            if s.verified:
                index = _trusted(s, c)
            else:
                index = _indexed(s, c, bytes(view[at : at + c.uncompressed_size]))
        if index is not None:
            for cid, entries in index.items():
                if channels is not None and cid not in channels:
                    continue
                offs.setdefault(cid, []).append(entries[:, 1].astype(np.int64) + at)
                times.setdefault(cid, []).append(entries[:, 0])
        else:
            _walk_into(view[at : at + c.uncompressed_size], at, channels, offs, times)
    return _finish_batch(view, offs, times, out)


def _index_pass(
    s: Scan, slots: list[tuple[ChunkRef, int]], channels: set[int] | None, n_buf: int
) -> tuple[Any, ...]:
    """The batch's message indexes, vouched for by the data section's CRC, read by one
    compiled pass (``wirekernel.index_rows``; judged by :func:`_trusted_batch`). Why: the
    same reading in Python (:func:`_trusted`, a numpy view and two conversions per index
    record, then a join per channel and a sort of each batch's rows into file order) was
    about 0.1 s of a 1000-chunk file's ``load()``, 14,000 records of a few dozen entries
    each. Pure (it runs on a worker thread): it reads the file, writes nothing."""
    from . import wirekernel

    p_ioff: list[int] = []
    p_cid: list[int] = []
    p_base: list[int] = []
    chunk_pairs = [0]
    for c, at in slots:
        assert c.message_index is not None
        for cid, ioff in c.message_index.items():
            p_ioff.append(ioff)
            p_cid.append(cid)
            p_base.append(at)
        chunk_pairs.append(len(p_ioff))
    wanted = sorted({c for c in p_cid if channels is None or c in channels})
    slot_of = {c: j for j, c in enumerate(wanted)}
    found = wirekernel.index_rows(
        np.frombuffer(s.data, dtype=np.uint8), np.array(p_ioff, dtype=np.int64),
        np.array(p_cid, dtype=np.int64),
        np.array([slot_of.get(c, -1) for c in p_cid], dtype=np.int64),
        np.array(p_base, dtype=np.int64), np.array(chunk_pairs, dtype=np.int64), len(wanted),
        n_buf,
    )  # fmt: skip
    return (p_ioff, wanted, *found)


def _trusted_batch(
    s: Scan, slots: list[tuple[ChunkRef, int]], out: np.ndarray, index: tuple[Any, ...]
) -> Batch:
    """The batch from its message indexes as :func:`_index_pass` read them. The checks are
    :func:`_trusted`'s (a record of another kind or channel is a corrupt file)."""
    for c, _at in slots:
        c.checked = True
    p_ioff, wanted, err, q, off, tim, seg, all_off, all_slot, ordered = index
    if err == 1:
        raise LogError(f"{s.path}: corrupt MCAP: no message index at byte {p_ioff[q]}")
    if err == 2:
        raise LogError(f"{s.path}: corrupt MCAP: message index channel mismatch")
    if err:
        raise LogError(f"{s.path}: corrupt MCAP: the message index at byte {p_ioff[q]} runs "
                       "past the file")  # fmt: skip
    offsets = {c: off[seg[j] : seg[j + 1]] for j, c in enumerate(wanted)}
    log_times = {c: tim[seg[j] : seg[j + 1]] for j, c in enumerate(wanted)}
    order = (all_off, np.array(wanted, dtype=np.int64)[all_slot]) if ordered else None
    return Batch(out, offsets, log_times, memoryview(out), order)  # type: ignore[arg-type]


def _walk_into(
    buf: Any, base: int, channels: set[int] | None,
    offs: dict[int, list[np.ndarray]], times: dict[int, list[np.ndarray]],
) -> None:  # fmt: skip
    """Each channel's message offsets (plus ``base``) and log times, by walking ``buf``."""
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


def _release(s: Scan, group: list[ChunkRef]) -> None:
    """Drop the pages of ``group``'s compressed chunks (and their message indexes, which
    follow them) from this process's memory: a batch's columns are built, its file bytes
    are not read again (a later read faults them in again from the page cache). Why: the
    mapped file counts in the resident set, as much again as the compressed file, which was
    the largest share of ``load()``'s peak above the frames after the columns."""
    if not isinstance(s.data, mmap.mmap) or not group or not hasattr(mmap, "MADV_DONTNEED"):
        return
    lo = group[0].offset // mmap.PAGESIZE * mmap.PAGESIZE
    hi = group[-1].offset + group[-1].length
    for ioff in (group[-1].message_index or {}).values():
        hi = max(hi, ioff)  # the indexes' records are short: their last page stays
    hi = hi // mmap.PAGESIZE * mmap.PAGESIZE
    if hi > lo:
        with contextlib.suppress(OSError, ValueError):
            s.data.madvise(mmap.MADV_DONTNEED, lo, hi - lo)


def _batch(
    s: Scan, group: list[ChunkRef], channels: set[int] | None, pending: _Pending | None = None
) -> Batch:
    try:
        return _batch_of(s, group, channels, pending)
    finally:
        _release(s, group)


def _batch_of(
    s: Scan, group: list[ChunkRef], channels: set[int] | None, pending: _Pending | None
) -> Batch:
    fast = _batch_parallel(s, group, channels, pending)
    if fast is not None:
        return fast
    parts: list[bytes] = []
    offs: dict[int, list[np.ndarray]] = {}
    times: dict[int, list[np.ndarray]] = {}
    base = 0
    for c in group:
        buf = _records(s, c)
        if buf is None:  # damaged: skipped, and named in s.damage
            continue
        index = None
        if c.message_index is not None:  # the data section's CRC vouches for an index as written
            index = _trusted(s, c) if s.verified else _indexed(s, c, buf)
        if index is not None:
            for cid, entries in index.items():
                if channels is not None and cid not in channels:
                    continue
                offs.setdefault(cid, []).append(entries[:, 1].astype(np.int64) + base)
                times.setdefault(cid, []).append(entries[:, 0])
        else:
            _walk_into(buf, base, channels, offs, times)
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
    raw: bytes | memoryview,
    offs: dict[int, list[np.ndarray]],
    times: dict[int, list[np.ndarray]],
    buf: np.ndarray | None = None,
) -> Batch:
    offsets = {cid: np.concatenate(v) for cid, v in offs.items()}
    log_times = {cid: np.concatenate(times[cid]).astype(np.uint64) for cid in offs}
    return Batch(np.frombuffer(raw, dtype=np.uint8) if buf is None else buf, offsets, log_times,
                 raw)  # fmt: skip


def message_at(raw: bytes | memoryview, off: int) -> tuple[int, bytes]:
    """``(log time, data)`` of the Message record at ``raw[off:]``."""
    (length,) = struct.unpack_from("<Q", raw, off + MESSAGE_LENGTH_AT)
    (t,) = struct.unpack_from("<Q", raw, off + MESSAGE_LOG_TIME_AT)
    return int(t), bytes(raw[off + MESSAGE_DATA_AT : off + RECORD_HEADER_SIZE + length])


def file_size(path: str | Path) -> int:
    return os.stat(path).st_size
