"""The threads of a cold ``load()`` (issue 17): numba's start-up on a thread of its own from
the start of ``load()``, the data CRC and the columns' first touch on the chunk workers,
batch buffers reused. None of them may change what is read, or how damage is reported."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bbs_replay.errors import LogError
from recorders import mcapscan, wirekernel
from recorders.reader import load

ROOT = Path(__file__).resolve().parent.parent
SYNTHETIC = ROOT / "fixtures" / "logs" / "synthetic.mcap"
GOLDEN = ROOT / "fixtures" / "logs" / "golden.mcap"


def outcome(path: Path) -> dict[str, Any]:
    """What ``load(path)`` gives, as JSON-able values: the one-line error, or the frames'
    rows and what the log says about its damage."""
    try:
        log = load(path)
    except LogError as err:
        return {"error": str(err)}
    return {
        "votes": log.votes.write_json(), "outputs": log.outputs.write_json(),
        "events": log.events.write_json(),
        "problems": [[p.check, p.count, p.example] for p in log.problems],
        "damage": log.damage, "recovered": log.recovered, "note": log.recovery_note,
    }  # fmt: skip


def damaged(tmp_path: Path) -> list[Path]:
    """A whole log and four kinds of damage, found while the kernels start: a changed byte
    in a chunk (chunk and data CRCs), a changed message index (set aside, chunk walked), a
    cut (recovery), and bad magic bytes (the one-line error)."""
    data = SYNTHETIC.read_bytes()
    s = mcapscan.scan(SYNTHETIC)
    try:
        chunk = s.chunks[1]
        index = next(iter(chunk.message_index.values())) if chunk.message_index else None
    finally:
        s.close()
    out = [tmp_path / "whole.mcap"]
    out[0].write_bytes(data)
    flip = bytearray(data)
    flip[chunk.records_offset + chunk.records_length // 2] ^= 0x40
    (tmp_path / "chunk.mcap").write_bytes(bytes(flip))
    out.append(tmp_path / "chunk.mcap")
    if index is not None:
        bad = bytearray(data)
        bad[index + 9] ^= 0x01  # the index's channel id
        (tmp_path / "index.mcap").write_bytes(bytes(bad))
        out.append(tmp_path / "index.mcap")
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) * 2 // 3])
    out.append(tmp_path / "cut.mcap")
    (tmp_path / "magic.mcap").write_bytes(b"\x00" + data[1:])
    out.append(tmp_path / "magic.mcap")
    return out


_CHILD = """
import json, sys
sys.path.insert(0, {tests!r})
from test_log_load_threads import outcome
from pathlib import Path
from recorders import wirekernel
assert not wirekernel._warm  # a fresh process: the kernels start in load()
print(json.dumps(outcome(Path(sys.argv[1]))))
t = wirekernel._warm[0]
t.join(60)
from bbs_replay import checkkernel
kernels = [wirekernel.index_rows, wirekernel.decode_rows, wirekernel.finish_rows,
           wirekernel.pick_rows, checkkernel.vote_checks]
print(json.dumps([[len(k.signatures) for k in kernels], t.is_alive()]))
"""


def test_damage_found_while_the_kernels_start_is_reported_the_same(tmp_path: Path) -> None:
    """Each file in a fresh process (numba's start-up thread runs while the file is scanned
    and its damage judged) gives what it gives in this one (numba started long ago)."""
    for path in damaged(tmp_path):
        code = _CHILD.format(tests=str(ROOT / "tests"))
        out = subprocess.run([sys.executable, "-c", code, str(path)], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)  # fmt: skip
        assert out.returncode == 0, out.stderr
        assert out.stderr == "", out.stderr  # nothing from the threads
        lines = out.stdout.strip().splitlines()
        got = json.loads(lines[0])
        assert got == outcome(path), path.name
        assert ("error" in got) == (path.name == "magic.mcap")
        overloads, alive = json.loads(lines[1])
        assert not alive
        if path.name == "whole.mcap":
            # the warm-up loads the overloads load() calls (read-only flags included), no
            # other: a second one would be loaded at the first real call, on its thread
            assert overloads == [1, 1, 1, 1, 1]


def test_a_warm_up_that_fails_changes_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    """The warm-up thread's kernel call raises: the thread ends quietly, load() neither
    hangs nor reads anything else (the real calls load the kernels themselves)."""
    want = outcome(SYNTHETIC)
    real = wirekernel.index_rows
    raised: list[str] = []
    hooked: list[Any] = []

    class Failing:
        signatures = real.signatures

        def __call__(self, *args: Any) -> Any:
            if threading.current_thread().name == "bbs-kernels":
                raised.append("warm-up")
                raise RuntimeError("a broken kernel cache")
            return real(*args)

    monkeypatch.setattr(wirekernel, "index_rows", Failing())
    monkeypatch.setattr(wirekernel, "_warm", [])
    monkeypatch.setattr(threading, "excepthook", hooked.append)
    assert outcome(SYNTHETIC) == want
    (t,) = wirekernel._warm
    assert isinstance(t, threading.Thread)
    t.join(30)
    assert not t.is_alive()
    assert raised == ["warm-up"]
    assert hooked == []  # suppressed: no traceback on stderr


def test_reused_batch_buffers_hold_what_fresh_ones_do() -> None:
    """Batch ``k + 2`` decompressed into batch ``k``'s buffer (one chunk a batch, so the
    buffers are reused many times, in sizes that differ) gives the same records."""
    s = mcapscan.scan(GOLDEN)
    t = mcapscan.scan(GOLDEN)
    try:
        assert len(s.chunks) >= 4
        n = 0
        fresh = mcapscan.iter_batches(s, None, batch_bytes=1)
        reused = mcapscan.iter_batches(t, None, batch_bytes=1, reuse=True)
        while True:
            a, b = next(fresh, None), next(reused, None)
            if a is None or b is None:
                assert a is None and b is None
                break
            assert len(a.raw) == len(b.raw) and bytes(a.raw) == bytes(b.raw)
            assert a.offsets.keys() == b.offsets.keys()
            for cid in a.offsets:
                assert np.array_equal(a.offsets[cid], b.offsets[cid])
                assert np.array_equal(a.log_times[cid], b.log_times[cid])
            n += 1
            del a, b  # the caller's side of reuse: nothing kept of a batch
        assert n == len(s.chunks)
    finally:
        s.close()
        t.close()


def test_fresh_arrays_are_writable_views_of_their_own_memory() -> None:
    a = mcapscan.fresh((3, 5), np.uint64)
    assert a.shape == (3, 5) and a.dtype == np.uint64 and a.flags.c_contiguous
    assert a.flags.writeable
    a[:] = 7
    assert int(a.sum()) == 7 * 15
    assert mcapscan.fresh(0, np.uint8).size == 0


def _summary_with(offset_of: Any) -> bytes:
    """golden.mcap with the first message index offset of its second chunk index set to
    ``offset_of(chunk offset, chunk length, offset)`` (the footer's summary CRC zeroed)."""
    data = bytearray(GOLDEN.read_bytes())
    fpos = len(data) - 8 - mcapscan.FOOTER_SIZE
    summary_start = int.from_bytes(data[fpos + 9 : fpos + 17], "little")
    data[fpos + 25 : fpos + 29] = bytes(4)  # no summary CRC: the chunk indexes are read
    pos, seen = summary_start, 0
    while pos < fpos:
        opcode = data[pos]
        length = int.from_bytes(data[pos + 1 : pos + 9], "little")
        if opcode == 0x08:  # a chunk index
            seen += 1
            if seen == 2:
                body = pos + 9
                chunk = int.from_bytes(data[body + 16 : body + 24], "little")
                size = int.from_bytes(data[body + 24 : body + 32], "little")
                at = body + 36 + 2  # the first entry's offset (after its channel id)
                old = int.from_bytes(data[at : at + 8], "little")
                data[at : at + 8] = offset_of(chunk, size, old).to_bytes(8, "little")
                return bytes(data)
        pos += 9 + length
    raise AssertionError("no second chunk index")


@pytest.mark.parametrize("case", ["misplaced", "no index there", "past 2**63"])
def test_message_index_offsets_checked_at_once_say_what_the_loop_says(
    case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The summary's message index offsets, checked in one pass, give the notes of the
    check one offset at a time (which says which one is wrong)."""
    offset_of = {
        "misplaced": lambda chunk, size, old: chunk + size // 2,
        "no index there": lambda chunk, size, old: old + 1,
        "past 2**63": lambda chunk, size, old: 2**63 + 5,
    }[case]
    path = tmp_path / "summary.mcap"
    path.write_bytes(_summary_with(offset_of))

    def scanned() -> tuple[Any, ...]:
        s = mcapscan.scan(path)
        try:
            return ([(d.check, d.note) for d in s.damage], s.walked, s.verified,
                    [(c.offset, c.length) for c in s.chunks])  # fmt: skip
        finally:
            s.close()

    got = scanned()
    assert got[0][0][0] == "summary" and got[1]  # set aside, the data section walked
    assert ("misplaced" in got[0][0][1]) == (case != "no index there")
    monkeypatch.setattr(mcapscan, "_indexes_placed", lambda *a: False)
    assert scanned() == got
    assert outcome(path)["problems"][0][0] == "summary"


def test_touching_the_columns_leaves_them_zero_and_writable() -> None:
    """Whole mappings are populated at once, parts of one (and numpy's own arrays) written;
    either way the columns read as zeros until the decode writes them."""
    from recorders.reader import _touch

    whole = mcapscan.fresh((2, 1000), np.uint64)
    part = mcapscan.fresh(4096, np.uint32)[:100]
    own = np.ones(10, dtype=np.uint32)
    _touch([whole, part, own])
    assert not whole.any() and not part.any() and not own.any()
    whole[1, 999] = 5
    assert int(whole.sum()) == 5


def _records(m: int) -> np.ndarray:
    """``m`` message records of channel 1 with empty data, 31 bytes each, padded."""
    rec = bytearray()
    for i in range(m):
        rec += bytes([5]) + (22).to_bytes(8, "little") + (1).to_bytes(2, "little")
        rec += (i).to_bytes(4, "little") + (1000 + i).to_bytes(8, "little")
        rec += (2000 + i).to_bytes(8, "little")
    return np.frombuffer(bytes(rec) + bytes(16), dtype=np.uint8)


@pytest.mark.parametrize("broken", [[], [2], [-3], [5, -3]])
def test_a_batch_decoded_in_two_halves_fails_where_it_fails_whole(
    broken: list[int], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The two halves of a batch (on two threads) give the same first failing row as one
    call over all of it (the caller then reads nothing of the batch: a corrupt file), and
    when none fails the same times and ``bad`` rows."""
    m = 40
    buf = _records(m)
    off = np.arange(m, dtype=np.int64) * 31
    for i in broken:
        off[i] = -1  # an index entry that points at no message
    results = []
    for split in (1 << 30, 4):
        monkeypatch.setattr(wirekernel, "_SPLIT_ROWS", split)
        log_t, pub_t = np.zeros(m, np.int64), np.zeros(m, np.int64)
        bad = np.zeros(m, dtype=bool)
        failed = wirekernel.decode_batch(
            buf, buf.size - 16, off, np.ones(m, np.int64), np.array([-1, -1]),
            np.zeros((1, 1, 3), np.int64), np.full((1, 64), -1, np.int64),
            np.zeros(1, np.int64), np.zeros(1, np.int64), np.zeros((1, 1, 2), np.int64),
            np.zeros((0, 2), np.int64), np.zeros(1, np.uint8), np.zeros((1, m), np.uint64), 0,
            np.zeros((1, m), np.int64), log_t, pub_t, bad,
        )  # fmt: skip
        results.append((failed, log_t.tolist(), pub_t.tolist(), bad.tolist()))
    first = min((i % m for i in broken), default=-1)
    assert results[0][0] == results[1][0] == first
    if not broken:
        assert results[0] == results[1]
        assert results[0][1] == [1000 + i for i in range(m)] and all(results[0][3])


def test_logs_decoded_in_two_halves_read_the_same(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every batch split in two halves (decoded at once on two threads) gives every
    fixture log, and each kind of damage, exactly what one pass gives."""
    paths = [*sorted((ROOT / "fixtures" / "logs").glob("*.mcap")), *damaged(tmp_path)]
    monkeypatch.setattr(wirekernel, "_SPLIT_ROWS", 1 << 30)
    whole = [outcome(p) for p in paths]
    monkeypatch.setattr(wirekernel, "_SPLIT_ROWS", 2)
    monkeypatch.setattr(wirekernel, "_cores", lambda: 2)
    assert [outcome(p) for p in paths] == whole


def test_decompressing_into_the_batch_accepts_no_more_than_the_plain_loop() -> None:
    """A chunk's zstd bytes decompressed straight into the batch buffer: accepted only when
    the plain loop (``ZstdDecompressor.decompress``) gives the same bytes; anything else
    (two frames, a size other than declared, a cut frame) is left to the plain loop."""
    import zstandard

    z = zstandard.ZstdCompressor()
    a, b = bytes(range(256)) * 40, bytes(reversed(range(256))) * 40
    cases = [
        (z.compress(a + b), len(a + b)), (z.compress(a) + z.compress(b), len(a + b)),
        (z.compress(a + b) + b"junk", len(a + b)), (z.compress(a), len(a + b)),
        (z.compress(a + b), len(a)), (z.compress(a + b)[:-3], len(a + b)),
        (zstandard.ZstdCompressor(write_content_size=False).compress(a + b), len(a + b)),
        (zstandard.ZstdCompressor(write_content_size=False).compress(a + b), len(a)),
        (b"not zstd at all", 4),
    ]  # fmt: skip
    d = zstandard.ZstdDecompressor()
    accepted = 0
    for raw, size in cases:
        try:
            plain: bytes | None = d.decompress(raw, max_output_size=size)
        except zstandard.ZstdError:
            plain = None
        slot = bytearray(size)
        n = mcapscan._decompress_into(d, memoryview(raw), memoryview(slot))
        if n >= 0:
            accepted += 1
            assert n == size and plain is not None and bytes(slot) == plain
    # the whole frame, with and without its size in the header, and the frame followed by
    # other bytes (which both ignore)
    assert accepted == 3


def test_a_zstd_frame_that_stops_short_is_left_to_the_plain_loop() -> None:
    """Every bit of a frame flipped, every cut, a skippable frame in front: what the batch
    buffer takes, the plain loop takes too, with the same bytes (a frame whose checksum
    flag is set without a checksum, or whose last block is not marked, once passed:
    zstd's stream reader gives no sign of a frame that stops short)."""
    import struct

    import zstandard

    d = zstandard.ZstdDecompressor()

    def plain(raw: bytes, size: int) -> bytes | None:
        try:
            out = d.decompress(raw, max_output_size=size)
        except zstandard.ZstdError:
            return None
        return bytes(out) if len(out) == size else None

    def straight(raw: bytes, size: int) -> bytes | None:
        slot = bytearray(size + 8)
        with memoryview(slot) as whole, whole[:size] as view:
            n = mcapscan._decompress_into(d, memoryview(raw), view)
        assert slot[size:] == bytes(8)  # nothing written past the slot
        return bytes(slot[:size]) if n == size else None

    data = b"hello world, hello world, hello!" * 3 + bytes(range(200))
    cases: list[tuple[bytes, int]] = []
    for checksum in (True, False):
        full = zstandard.ZstdCompressor(write_checksum=checksum).compress(data)
        for i in range(len(full)):
            for b in range(8):
                raw = bytearray(full)
                raw[i] ^= 1 << b
                cases.append((bytes(raw), len(data)))
        cases += [(full[:k], len(data)) for k in range(len(full))]
        cases.append((b"\x50\x2a\x4d\x18" + struct.pack("<I", len(data)) + data + full,
                      len(data)))  # fmt: skip
    taken = 0
    for raw, size in cases:
        got = straight(raw, size)
        if got is not None:
            taken += 1
            assert got == plain(raw, size)
    assert taken  # the untouched bits of the frame (some are free) still take the fast path


def test_name_columns_built_batch_by_batch_are_the_ones_built_at_the_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every chunk its own batch, so each name column is built in parts on the names
    thread (names first seen in later batches included): the frames are the ones built at
    the end in one gather, for whole and damaged logs alike."""
    from functools import partial

    from recorders import reader

    paths = [SYNTHETIC, GOLDEN, *damaged(tmp_path)]
    monkeypatch.setattr(reader, "iter_batches", partial(mcapscan.iter_batches, batch_bytes=1))
    monkeypatch.setattr(reader._Table, "names_ahead", lambda *a: None)
    at_end = [outcome(p) for p in paths]
    monkeypatch.undo()
    monkeypatch.setattr(reader, "iter_batches", partial(mcapscan.iter_batches, batch_bytes=1))
    parts: list[int] = []
    real = reader._frame

    def frame(table: Any, *args: Any) -> Any:
        parts.append(max((len(p) for p in table.parts.values()), default=0))
        return real(table, *args)

    monkeypatch.setattr(reader, "_frame", frame)
    assert [outcome(p) for p in paths] == at_end
    assert max(parts) >= 3  # in parts, on the names thread
