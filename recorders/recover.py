"""``bbs recover LOG -o FIXED.mcap``: a whole file from a truncated or damaged one.

Everything the reader can read of ``LOG`` (every chunk that holds, schemas, channels,
metadata; damaged chunks and unreadable bytes skipped, as :func:`recorders.mcapscan.scan`
finds them) is copied record by record, message bytes unchanged and in file order, into a
new file with fresh chunks, message indexes, a summary and a footer. Its ``bbs.summary``
metadata is marked ``recovered = "true"`` with a ``recovery_note`` saying what was lost, so
the copy is never taken for an original (docs/log-format.md, "Recovery").
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from bbs_replay.errors import LogError, WriteError

from .mcapio import MESSAGE_CHANNEL_AT, ChunkedWriter
from .mcapscan import corrupt_as_log_error, iter_batches, scan
from .reader import recovery_note

SUMMARY = "bbs.summary"


@dataclass
class Recovered:
    """What :func:`recover` wrote."""

    messages: int = 0
    chunks_read: int = 0
    skipped_messages: int = 0  # messages of channels whose channel record was lost
    damage: list[str] = field(default_factory=list)
    note: str = ""


def recover(
    src: str | Path, dst: str | Path | IO[bytes], *, compression: str = "zstd"
) -> Recovered:
    """Copy what can be read of ``src`` into a whole MCAP file ``dst`` (a path or a binary
    stream); :class:`LogError` if ``src`` is not an MCAP file, :class:`WriteError` if ``dst``
    cannot be written."""
    s = scan(src)
    out = Recovered(chunks_read=len(s.chunks))
    try:
        with corrupt_as_log_error(src):
            stream: IO[bytes]
            if isinstance(dst, str | Path):
                try:
                    stream = open(dst, "wb")  # noqa: SIM115 - closed below
                except OSError as err:
                    raise WriteError(dst, err) from err
            else:
                stream = dst
            name = str(dst) if isinstance(dst, str | Path) else str(getattr(dst, "name", "-"))
            try:
                _copy(s, stream, compression, out)
            except OSError as err:
                raise WriteError(name, err) from err
            finally:
                if isinstance(dst, str | Path):
                    stream.close()
    finally:
        s.close()
    return out


def _copy(s: object, stream: IO[bytes], compression: str, out: Recovered) -> None:
    from .mcapscan import Scan

    assert isinstance(s, Scan)
    w = ChunkedWriter(stream, compression=compression, flush_interval_s=1e9)
    w.start(profile="bbs", library="bbs-replay recover")
    for name in sorted(s.metadata, key=lambda n: (n != "bbs.run", n)):  # bbs.run first
        if name != SUMMARY:
            w.add_metadata(name, s.metadata[name])
    schema_ids = {sid: w.add_schema(sc.name, sc.encoding, sc.data)
                  for sid, sc in sorted(s.schemas.items())}  # fmt: skip
    channel_ids = {
        cid: w.add_channel(ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0),
                           dict(ch.metadata))
        for cid, ch in sorted(s.channels.items())
    }  # fmt: skip
    for batch in iter_batches(s, None):
        rows = sorted((int(off), cid) for cid, offs in batch.offsets.items() for off in offs)
        raw = batch.raw
        for off, cid in rows:
            new = channel_ids.get(cid)
            if new is None:
                out.skipped_messages += 1
                continue
            (length,) = struct.unpack_from("<Q", raw, off + 1)
            record = bytearray(raw[off : off + 9 + length])
            struct.pack_into("<H", record, MESSAGE_CHANNEL_AT, new)
            (log_time,) = struct.unpack_from("<Q", record, 15)
            w.add_record(new, log_time, bytes(record))
            out.messages += 1
    out.damage = [d.note for d in s.damage]
    lost = [*out.damage]
    if s.truncated:
        lost.insert(0, recovery_note(s, out.messages))
    if out.skipped_messages:
        lost.append(f"{out.skipped_messages} messages of channels whose channel record was lost")
    out.note = ("recovered by bbs recover: " + "; ".join(lost)) if lost else (
        "recovered by bbs recover: nothing was damaged")  # fmt: skip
    summary = dict(s.metadata.get(SUMMARY, {}))
    if not summary:  # the writer died before it: say what is known
        summary = {"interrupted": "true", "mission": "{}"}
    summary |= {"recovered": "true", "recovery_note": out.note}
    w.add_metadata(SUMMARY, summary)
    w.finish()


__all__ = ["LogError", "Recovered", "recover"]
