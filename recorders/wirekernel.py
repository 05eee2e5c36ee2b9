"""The compiled (numba) pass of :func:`recorders.reader.load`: one batch's vote or output
records, located by the message indexes, checked and decoded straight into the columns.

Why a hand-written fast path: the numpy decoders it replaces (a fixed-layout decoder for
messages of one layout, ``wire.decode_flat`` for the rest) cost a gather per field and a
``messages x width`` block per layout, plus a numpy header pass over every record: about
0.6 s of a 0.9-1.0 s ``load()`` of 1.2 million messages, and their per-batch arrays, joined
at the end, were much of its peak memory above the frames. This kernel walks each record
once, in file order, and writes each field into its preallocated column: no intermediate
arrays of the batch's size but the ``bad`` mask and the two record times.

It is a *general* protobuf decoder of flat messages driven by the schema embedded in the
file (each field's number, wire type and declared kind, from :func:`wire.field_kinds`), so a
stranger's producer (fields in any order, absent defaults, repeated occurrences) takes the
same path. It follows :func:`wire.decode_flat`'s rules exactly: fields in any order, absent
fields take their default, the last occurrence wins, unknown fields are skipped by wire
type; a wire type that does not match the declared one, a group, field number 0, a varint or
length running past the message end, marks the message ``bad``, and so does a string field
that is not empty and not one of the names it is expected to be (the topic's effector or
behavior, a known winner): the caller decodes those few with the generic decoder, which
also notes what they break. The record checks are the reader's (an index entry pointing at
no message of its channel is an error for the whole file).

Compiled code is cached on disk (``cache=True``) like ``bbs_replay/policies/kernels.py``'s;
the kernel releases the GIL (``nogil``), so the worker threads decompress the next batch
while it runs.
"""

from __future__ import annotations

import functools
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numba import njit

from bbs_replay.jitcache import ensure_cache_dir

from .cores import usable_cores

ensure_cache_dir(__file__)  # before the kernels: see bbs_replay/jitcache.py

# kinds (the reader maps wire.field_kinds' names to these numbers: see reader._KIND_CODES)
F64, F32, VARINT, UVARINT, VARINT32, ZIGZAG, U64, I64, U32, I32, BOOL, BYTES = range(12)
UVARINT32, ZIGZAG32 = 12, 13  # uint32, sint32: protobuf keeps a varint's low 32 bits
# what a column holds: a double's bits, an int64's bits, 0/1, a string's matched name
T_F64, T_I64, T_BOOL, T_STR = range(4)

_OPCODE_MESSAGE = 5
_LENGTH_AT = 1
_CHANNEL_AT = 9
_LOG_TIME_AT = 15
_PUBLISH_TIME_AT = 23
_DATA_AT = 31
_HEADER = 9
_FIXED_BODY = _DATA_AT - _HEADER


@njit(cache=True, inline="always")
def _u64(buf, p):
    v = np.uint64(0)
    for k in range(8):
        v |= np.uint64(buf[p + k]) << np.uint64(8 * k)
    return v


@njit(cache=True, inline="always")
def _varint(buf, p, end):
    """(value, position after it); position -1 marks a bad varint (too long or past end)."""
    v = np.uint64(0)
    for k in range(10):
        if p + k >= end:
            return v, -1
        b = buf[p + k]
        v |= np.uint64(b & 0x7F) << np.uint64(7 * k)
        if b < 0x80:
            return v, p + k + 1
    return v, -1


_TEMPLATES = 4  # layouts remembered per channel (round robin)
_MAX_SIZE = 256  # longer messages are always parsed field by field
_MAX_OCCURRENCES = 32


@njit(cache=True, nogil=True)
def decode_rows(buf, n_data, off, cid, chan_k, spec, slot_of, tgt, orow, cand, centry, cbytes,
                out, at, sidx, s_at, log_t, pub_t, bad):
    """Check and decode the message records at ``buf[off[i]:]`` (channel ``cid[i]``).

    ``chan_k[c]``: the spec row of channel ``c`` (-1: no bulk decoding, every row ``bad``).
    ``spec[k, j]``: (field number (0: absent from the schema), wire type, kind) of column
    ``j`` for spec row ``k``, and ``slot_of[k, number]`` the column of a small field number
    (-1: none); ``tgt[j]`` what column ``j`` holds. ``cand[k, j]``: (first, count) of the
    names a string column may hold, as ``centry`` (offset, length) into ``cbytes``; its
    column receives the matched name's number, -1 for an absent or empty string. Row ``i``
    of a numeric column ``j`` is ``out[orow[j], at + i]``, of a string column
    ``sidx[orow[j], s_at + i]``; ``log_t``, ``pub_t`` and ``bad`` are per row (so two
    calls on two threads can decode the two halves of a batch into the same blocks).
    Returns -1, or the first row whose record does not hold.

    Layouts: a message parsed field by field (and whole) becomes its channel's template:
    the bytes that fix its structure (tags, length prefixes, varints' continuation bits)
    and where each field occurrence's value is. A later message of the same length with
    the same structure bytes parses exactly the same way (the same fields in the same
    order, the same lengths), so its values are read at the template's offsets without the
    data-dependent branches of the field-by-field parse (3-4x faster here); its strings are
    matched against the expected names like any other's."""
    m = off.shape[0]
    nb = buf.shape[0]
    nf = tgt.shape[0]
    nk = spec.shape[0]
    vals = np.zeros(nf, dtype=np.uint64)
    sat = np.zeros(nf, dtype=np.int64)
    sln = np.zeros(nf, dtype=np.int64)
    s32 = np.zeros(1, dtype=np.uint32)
    f32 = s32.view(np.float32)
    s64 = np.zeros(1, dtype=np.uint64)
    f64 = s64.view(np.float64)
    i64 = s64.view(np.int64)
    nt = nk * _TEMPLATES
    t_len = np.zeros(nt, dtype=np.int64)  # 0: an empty template slot
    t_npos = np.zeros(nt, dtype=np.int64)  # the template's structure bytes: how many,
    t_pos = np.zeros((nt, _MAX_SIZE), dtype=np.int64)  # where,
    t_want = np.zeros((nt, _MAX_SIZE), dtype=np.uint8)  # their bits under
    t_mask = np.zeros((nt, _MAX_SIZE), dtype=np.uint8)  # the mask
    t_nocc = np.zeros(nt, dtype=np.int64)
    t_occ = np.zeros((nt, _MAX_OCCURRENCES, 4), dtype=np.int64)  # column, wire type, at, len
    t_next = np.zeros(nk, dtype=np.int64)
    occ = np.zeros((_MAX_OCCURRENCES, 4), dtype=np.int64)
    mask = np.zeros(_MAX_SIZE, dtype=np.uint8)
    for i in range(m):
        o = off[i]
        if o < 0 or o + _DATA_AT > nb:
            return i
        length = _u64(buf, o + _LENGTH_AT)
        chan = np.int64(buf[o + _CHANNEL_AT]) | (np.int64(buf[o + _CHANNEL_AT + 1]) << 8)
        if buf[o] != _OPCODE_MESSAGE or length >= np.uint64(1 << 56) or chan != cid[i]:
            return i
        end = o + _HEADER + np.int64(length)
        if end > n_data or np.int64(length) < _FIXED_BODY:
            return i
        log_t[i] = np.int64(_u64(buf, o + _LOG_TIME_AT))
        pub_t[i] = np.int64(_u64(buf, o + _PUBLISH_TIME_AT))
        k = chan_k[chan] if chan < chan_k.shape[0] else -1
        if k < 0:
            bad[i] = True
            continue
        for j in range(nf):
            vals[j] = 0
            sln[j] = 0
        start = o + _DATA_AT
        size = end - start
        hit = -1
        if size <= _MAX_SIZE:
            for ti in range(k * _TEMPLATES, (k + 1) * _TEMPLATES):
                if t_len[ti] != size:
                    continue
                same = True
                for e in range(t_npos[ti]):
                    if (buf[start + t_pos[ti, e]] & t_mask[ti, e]) != t_want[ti, e]:
                        same = False
                        break
                if same:
                    hit = ti
                    break
        ok = True
        if hit >= 0:
            for e in range(t_nocc[hit]):
                j, wt, ln = t_occ[hit, e, 0], t_occ[hit, e, 1], t_occ[hit, e, 3]
                q = start + t_occ[hit, e, 2]
                if wt == 1:
                    vals[j] = _u64(buf, q)
                elif wt == 5:
                    vals[j] = _u64(buf, q) & np.uint64(0xFFFFFFFF)
                elif wt == 0:
                    v = np.uint64(0)
                    for b in range(ln):
                        v |= np.uint64(buf[q + b] & 0x7F) << np.uint64(7 * b)
                    vals[j] = v
                else:
                    sat[j] = q
                    sln[j] = ln
        else:
            nocc = 0
            for b in range(min(size, _MAX_SIZE)):
                mask[b] = 0
            p = start
            while p < end:
                p0 = p
                tag, p = _varint(buf, p, end)
                if p < 0:
                    ok = False
                    break
                fnum = np.int64(tag >> np.uint64(3))
                wt = np.int64(tag & np.uint64(7))
                # what protobuf refuses as corrupt (field 0, a number past 2**29 - 1, a tag
                # longer than 5 bytes) goes to the generic decoder, which says so
                if fnum == 0 or fnum > (1 << 29) - 1 or p - p0 > 5:
                    ok = False
                    break
                v = np.uint64(0)
                vat = p
                vln = np.int64(0)
                if wt == 0:
                    v, p = _varint(buf, p, end)
                    if p < 0:
                        ok = False
                        break
                    vln = p - vat
                elif wt == 1:
                    if p + 8 > end:
                        ok = False
                        break
                    v = _u64(buf, p)
                    p += 8
                elif wt == 5:
                    if p + 4 > end:
                        ok = False
                        break
                    v = _u64(buf, p) & np.uint64(0xFFFFFFFF)
                    p += 4
                elif wt == 2:
                    ln, q = _varint(buf, p, end)
                    if q < 0 or ln > np.uint64(1 << 40) or q + np.int64(ln) > end:
                        ok = False
                        break
                    vat = q
                    vln = np.int64(ln)
                    v = ln
                    p = q + np.int64(ln)
                else:
                    ok = False
                    break
                j = -1
                if fnum < slot_of.shape[1]:
                    j = slot_of[k, fnum]
                else:
                    for jj in range(nf):
                        if spec[k, jj, 0] == fnum:
                            j = jj
                if j >= 0 and spec[k, j, 1] != wt:
                    ok = False
                    break
                if j >= 0:
                    if wt == 2:
                        sat[j] = vat
                        sln[j] = vln
                    else:
                        vals[j] = v
                # the template: structure bytes, and the occurrences the columns take
                if size <= _MAX_SIZE:
                    for b in range(p0 - start, vat - start):
                        mask[b] = 0xFF  # tag and length prefix
                    if wt == 0:
                        for b in range(vat - start, p - start):
                            mask[b] = 0x80  # a varint's length: its continuation bits
                    if j >= 0:
                        if nocc < _MAX_OCCURRENCES:
                            occ[nocc, 0] = j
                            occ[nocc, 1] = wt
                            occ[nocc, 2] = vat - start
                            occ[nocc, 3] = vln
                        nocc += 1
            if ok and size <= _MAX_SIZE and nocc <= _MAX_OCCURRENCES:
                ti = k * _TEMPLATES + t_next[k]
                t_next[k] = (t_next[k] + 1) % _TEMPLATES
                t_len[ti] = size
                t_nocc[ti] = nocc
                npos = 0
                for b in range(size):
                    if mask[b]:
                        t_pos[ti, npos] = b
                        t_mask[ti, npos] = mask[b]
                        t_want[ti, npos] = buf[start + b] & mask[b]
                        npos += 1
                t_npos[ti] = npos
                for e in range(nocc):
                    for x in range(4):
                        t_occ[ti, e, x] = occ[e, x]
        if not ok:
            bad[i] = True
            continue
        for j in range(nf):
            t = tgt[j]
            if t == T_STR:
                got = -1
                if sln[j] > 0:
                    first, count = cand[k, j, 0], cand[k, j, 1]
                    for e in range(first, first + count):
                        co, cl = centry[e, 0], centry[e, 1]
                        if cl != sln[j]:
                            continue
                        same = True
                        for b in range(cl):
                            if buf[sat[j] + b] != cbytes[co + b]:
                                same = False
                                break
                        if same:
                            got = e - first
                            break
                    if got < 0:
                        ok = False
                        break
                sidx[orow[j], s_at + i] = got
                continue
            kind = spec[k, j, 2]
            r = vals[j]
            isfloat = False
            if kind == F64:
                isfloat = True
            elif kind == F32:
                s32[0] = np.uint32(r & np.uint64(0xFFFFFFFF))
                f64[0] = np.float64(f32[0])
                r = s64[0]
                isfloat = True
            elif kind in (VARINT32, I32):
                r &= np.uint64(0xFFFFFFFF)
                if r & np.uint64(0x80000000):
                    r |= np.uint64(0xFFFFFFFF00000000)
            elif kind == ZIGZAG:
                r = (r >> np.uint64(1)) ^ (np.uint64(0) - (r & np.uint64(1)))
            elif kind == UVARINT32:
                r &= np.uint64(0xFFFFFFFF)
            elif kind == ZIGZAG32:  # the low 32 bits' zigzag, sign-extended to 64
                r &= np.uint64(0xFFFFFFFF)
                r = (r >> np.uint64(1)) ^ (np.uint64(0) - (r & np.uint64(1)))
            elif kind == BOOL:
                r = np.uint64(1) if r != np.uint64(0) else np.uint64(0)
            # VARINT, I64: int64 bits; UVARINT, U64, U32: uint64 values
            if t == T_F64 and not isfloat:
                if kind in (UVARINT, U64, U32):
                    f64[0] = np.float64(r)
                else:
                    s64[0] = r
                    f64[0] = np.float64(i64[0])
                r = s64[0]
            elif t == T_BOOL:
                r = np.uint64(1) if r != np.uint64(0) else np.uint64(0)
            elif kind in (UVARINT, U64) and r >= np.uint64(1 << 63):
                ok = False  # beyond an int64 column: the generic decoder judges the message
                break
            out[orow[j], at + i] = r
        if not ok:
            bad[i] = True
    return -1


# Why two threads: this pass is most of a load()'s work on the calling thread (0.14 s of
# 0.32 s on the 1.2M-message benchmark log) while the other core, after its share of the
# decompression, waits. Rows are independent (a record's checks and fields are its own; the
# layouts remembered are only a shortcut, each call learns its own), so the halves of a
# batch are decoded at once into disjoint rows of the same blocks and give the same bytes.
_SPLIT_ROWS = 16_384  # fewer rows: one call (the hand-off would cost more than it saves)
_SIDE: dict[str, ThreadPoolExecutor] = {}
_SIDE_LOCK = threading.Lock()


@functools.cache
def _cores() -> int:
    return usable_cores()  # (once per process: it reads the cgroup's files)


def side_thread(name: str = "bbs-decode") -> ThreadPoolExecutor:
    """The reader's thread of its own named ``name`` (made at its first use, then kept):
    the decode's second halves, the name columns' gathers."""
    with _SIDE_LOCK:
        if name not in _SIDE:
            _SIDE[name] = ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
        return _SIDE[name]


def decode_batch(buf: np.ndarray, n_data: int, off: np.ndarray, cid: np.ndarray,
                 *tables_out_at_sidx_log_t_pub_t_bad: Any) -> int:
    """:func:`decode_rows` over all of a batch's rows (``sidx`` and the per-row arrays have
    one column per row): with more than one core and enough rows, the second half on a
    thread of its own while this one decodes the first. Returns what
    :func:`decode_rows` returns for the whole batch."""
    *tables, out, at, sidx, log_t, pub_t, bad = tables_out_at_sidx_log_t_pub_t_bad
    kernel: Any = decode_rows
    m = off.shape[0]
    if m < 2 * _SPLIT_ROWS or _cores() < 2:
        return int(kernel(buf, n_data, off, cid, *tables, out, at, sidx, 0, log_t, pub_t, bad))
    h = m // 2
    args = (buf, n_data, off[h:], cid[h:], *tables, out, at + h, sidx, h, log_t[h:],
            pub_t[h:], bad[h:])  # fmt: skip
    second = side_thread().submit(kernel, *args)
    first = int(kernel(buf, n_data, off[:h], cid[:h], *tables, out, at, sidx, 0, log_t[:h],
                       pub_t[:h], bad[:h]))  # fmt: skip
    rest = int(second.result())
    if first >= 0:
        return first
    return rest + h if rest >= 0 else -1


@njit(cache=True, inline="always")
def _u32(buf, p):
    return np.int64(buf[p]) | (np.int64(buf[p + 1]) << 8) | (np.int64(buf[p + 2]) << 16) | (
        np.int64(buf[p + 3]) << 24
    )


@njit(cache=True, nogil=True)
def index_rows(data, p_ioff, p_cid, p_slot, p_base, chunk_pairs, nslot, n_buf):
    """One batch's message index records (``data``: the file's bytes), read and checked.

    Pair ``q`` is the index record at ``p_ioff[q]`` of channel ``p_cid[q]`` of a chunk
    whose records start at ``p_base[q]`` in the batch buffer (``n_buf`` bytes long);
    ``p_slot[q]`` is its channel's column (-1: not wanted: checked, not read); chunk ``k``'s
    pairs are ``chunk_pairs[k]`` up to ``chunk_pairs[k + 1]``. Returns ``(error, pair, off,
    time, seg, all_off, all_slot, sorted)``: ``error`` 0, or 1 (no message index record at
    the pair's offset), 2 (one of another channel), 3 (entries that run past the file or do
    not pair); per channel column ``j`` its entries' record offsets (plus the base) and log
    times in chunk order at ``seg[j]:seg[j + 1]``; and every wanted entry in file order
    when that order is sure (``sorted``; else the caller sorts)."""
    npairs = p_ioff.shape[0]
    size = data.shape[0]
    cnt = np.zeros(npairs, dtype=np.int64)
    per = np.zeros(nslot, dtype=np.int64)
    empty_i = np.zeros(0, dtype=np.int64)
    empty_u = np.zeros(0, dtype=np.uint64)
    for q in range(npairs):
        o = p_ioff[q]
        if o < 0 or o + 15 > size or data[o] != 0x07:
            return 1, q, empty_i, empty_u, empty_i, empty_i, empty_i, False
        ch = np.int64(data[o + 9]) | (np.int64(data[o + 10]) << 8)
        if ch != p_cid[q]:
            return 2, q, empty_i, empty_u, empty_i, empty_i, empty_i, False
        nbytes = _u32(data, o + 11)
        if o + 15 + nbytes > size or (nbytes // 8) % 2:
            return 3, q, empty_i, empty_u, empty_i, empty_i, empty_i, False
        cnt[q] = nbytes // 16
        if p_slot[q] >= 0:
            per[p_slot[q]] += cnt[q]
    seg = np.zeros(nslot + 1, dtype=np.int64)
    for j in range(nslot):
        seg[j + 1] = seg[j] + per[j]
    total = seg[nslot]
    off = np.empty(total, dtype=np.int64)
    tim = np.empty(total, dtype=np.uint64)
    all_off = np.empty(total, dtype=np.int64)
    all_slot = np.empty(total, dtype=np.int64)
    fill = seg[:nslot].copy()
    lo = np.zeros(npairs, dtype=np.int64)
    hi = np.zeros(npairs, dtype=np.int64)
    slot_at = np.empty(total, dtype=np.int64)
    bucket = np.full(1 << 12, -1, dtype=np.int64)
    ordered = True
    e = 0
    for k in range(chunk_pairs.shape[0] - 1):
        for q in range(chunk_pairs[k], chunk_pairs[k + 1]):
            j = p_slot[q]
            if j < 0:
                continue
            lo[q] = fill[j]
            at = p_ioff[q] + 15
            for r in range(cnt[q]):
                x = fill[j]
                tim[x] = _u64(data, at + 16 * r)
                off[x] = np.int64(_u64(data, at + 16 * r + 8)) + p_base[q]
                fill[j] = x + 1
            hi[q] = fill[j]
        if not ordered:
            continue
        # file order by buckets: records are at least _DATA_AT bytes long, so two messages'
        # offsets never share a bucket of that width (if they do, the index is not as a
        # writer makes one: the caller sorts)
        first, last = chunk_pairs[k], chunk_pairs[k + 1]
        if first == last:
            continue
        base = p_base[first]
        span = 0
        for q in range(first, last):
            if p_slot[q] >= 0:
                for x in range(lo[q], hi[q]):
                    if off[x] < base or off[x] >= n_buf:  # no message: the caller says so
                        ordered = False
                    span = max(span, (off[x] - base) // _DATA_AT + 1)
        if not ordered:
            continue
        if span > bucket.shape[0]:
            bucket = np.full(2 * span, -1, dtype=np.int64)
        for q in range(first, last):
            if p_slot[q] < 0:
                continue
            for x in range(lo[q], hi[q]):
                b = (off[x] - base) // _DATA_AT
                if b < 0 or bucket[b] >= 0:
                    ordered = False
                    break
                bucket[b] = x
                slot_at[x] = p_slot[q]
        for b in range(span):
            x = bucket[b]
            if x >= 0:
                all_off[e] = off[x]
                all_slot[e] = slot_at[x]
                e += 1
                bucket[b] = -1
        if not ordered:
            bucket[:] = -1
    return 0, -1, off, tim, seg, all_off, all_slot, ordered


@njit(cache=True, nogil=True)
def pick_rows(all_off, all_cid, want):
    """The entries (record offset, channel) of the channels ``want`` marks, in their order:
    one pass (it was a mask, a lookup and two masked copies per batch and kind)."""
    m = all_off.shape[0]
    top = want.shape[0]
    n = 0
    for i in range(m):
        c = all_cid[i]
        if c < top and want[c]:
            n += 1
    off = np.empty(n, dtype=np.int64)
    cid = np.empty(n, dtype=np.int64)
    k = 0
    for i in range(m):
        c = all_cid[i]
        if c < top and want[c]:
            off[k] = all_off[i]
            cid[k] = c
            k += 1
    return off, cid


@njit(cache=True, nogil=True)
def finish_rows(cid, lut_a, out_a, lut_b, out_b, used_a, used_b, own, rec, own2, rec2, bad):
    """The rest of a decoded batch, in one pass over its rows (it was eight numpy passes
    and gathers, 0.05 s of the benchmark log's load()): each name column's code from the
    row's channel (``out_a[i] = lut_a[cid[i]]``; ``out_b`` likewise unless it is empty),
    ``used_a``/``used_b`` marking the codes of the rows that are not ``bad`` (the caller
    adds those of the ``bad`` rows it decodes itself), an own time of 0 set to the record's
    (``own[i] = rec[i]``; ``own2`` with ``rec2`` likewise unless empty), and the rows not
    ``bad`` whose own times then disagree with the record's. Returns (``bad`` rows, rows
    that disagree, the first of them or -1)."""
    m = cid.shape[0]
    two = out_b.shape[0] > 0
    times2 = own2.shape[0] > 0
    n_bad = 0
    n_off = 0
    first = -1
    for i in range(m):
        c = cid[i]
        a = lut_a[c]
        out_a[i] = a
        if two:
            b = lut_b[c]
            out_b[i] = b
        if own[i] == 0:
            own[i] = rec[i]
        off = own[i] != rec[i]
        if times2:
            if own2[i] == 0:
                own2[i] = rec2[i]
            off = off or own2[i] != rec2[i]
        if bad[i]:
            n_bad += 1
            continue
        used_a[a] = True
        if two:
            used_b[b] = True
        if off:
            n_off += 1
            if first < 0:
                first = i
    return n_bad, n_off, first


_warm: list[object] = []


def warm_up() -> None:
    """Load both kernels (numba's start-up and the cached code: about 0.1-0.2 s, once per
    process) on a thread of their own, so that it overlaps the scan of the file and the
    first batch's decompression, which release the GIL. The first real call waits for it
    (numba's dispatcher lock) if it is not done."""
    if _warm:
        return
    import contextlib

    def run() -> None:
        # a failure here (a broken cache, say) is left to the first real call, which then
        # loads or compiles the kernel itself and raises what it raises
        with contextlib.suppress(Exception):
            # the argument types of the reader's calls, read-only flags included (another
            # type is another overload: loaded from the cache at the first real call, on
            # the calling thread): the mapped file and the names' bytes are read-only
            z = np.zeros(0, dtype=np.int64)
            u8 = np.zeros(16, dtype=np.uint8)
            ro = np.frombuffer(bytes(16), dtype=np.uint8)
            index_rows(ro, z, z, z, z, np.zeros(1, np.int64), 0, 0)
            u32 = np.zeros(0, dtype=np.uint32)
            no = np.zeros(0, dtype=np.bool_)
            finish_rows(z, u32, u32, u32, u32, no, no, z, z, z, z, no)
            pick_rows(z, z, np.zeros(1, dtype=np.bool_))
            from bbs_replay import checkkernel  # check_log's, at the end of a big load()

            checkkernel.warm_up()
            decode_rows(u8, 0, z, z, z, np.zeros((1, 1, 3), np.int64),
                        np.zeros((1, 64), np.int64), np.zeros(1, np.int64),
                        np.zeros(1, np.int64), np.zeros((1, 1, 2), np.int64),
                        np.zeros((0, 2), np.int64), ro, np.zeros((1, 0), np.uint64), 0,
                        np.zeros((1, 0), np.int64), 0, z, z,
                        np.zeros(0, dtype=np.bool_))  # fmt: skip

    t = threading.Thread(target=run, name="bbs-kernels", daemon=True)
    _warm.append(t)
    t.start()
