"""Vectorized protobuf wire-format decoding of flat messages (numpy, no per-message Python).

:func:`decode_flat` parses many small messages at once: one loop iteration per field
occurrence, each iteration a handful of numpy gathers over every message still being parsed.
It follows the protobuf rules a generic decoder follows for scalar fields: fields in any
order, absent fields take their default, the last occurrence wins, unknown fields are skipped
by wire type. Anything it does not handle exactly (a wire type that does not match the
declared type, groups, a varint or length running past the message end) marks that message
``bad``; the caller decodes those few with the generic decoder.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from google.protobuf.descriptor import FieldDescriptor as FD  # noqa: N817

# declared type -> (wire type, kind)
_KIND: dict[int, tuple[int, str]] = {
    FD.TYPE_DOUBLE: (1, "f64"),
    FD.TYPE_FLOAT: (5, "f32"),
    FD.TYPE_INT64: (0, "varint"),
    FD.TYPE_UINT64: (0, "uvarint"),
    FD.TYPE_INT32: (0, "varint32"),
    FD.TYPE_UINT32: (0, "uvarint"),
    FD.TYPE_SINT64: (0, "zigzag"),
    FD.TYPE_SINT32: (0, "zigzag"),
    FD.TYPE_FIXED64: (1, "u64"),
    FD.TYPE_SFIXED64: (1, "i64"),
    FD.TYPE_FIXED32: (5, "u32"),
    FD.TYPE_SFIXED32: (5, "i32"),
    FD.TYPE_BOOL: (0, "bool"),
    FD.TYPE_ENUM: (0, "varint32"),
    FD.TYPE_STRING: (2, "bytes"),
    FD.TYPE_BYTES: (2, "bytes"),
}


@dataclass
class Views:
    """Unaligned little-endian views of one buffer at every byte offset."""

    u8: np.ndarray
    u32: np.ndarray
    u64: np.ndarray
    n: int

    @classmethod
    def of(cls, buf: np.ndarray) -> Views:
        n = len(buf)
        u32 = np.ndarray(shape=(n - 3,), dtype="<u4", buffer=buf, offset=0, strides=(1,))
        u64 = np.ndarray(shape=(n - 7,), dtype="<u8", buffer=buf, offset=0, strides=(1,))
        return cls(buf, u32, u64, n)


@dataclass
class Column:
    values: np.ndarray  # the decoded values (strings: start offsets into the buffer)
    present: np.ndarray  # bool: the field occurred in the message
    length: np.ndarray | None = None  # strings/bytes: byte length


def field_kinds(descriptor: object, names: list[str]) -> dict[str, tuple[int, int, str]] | None:
    """``name -> (number, wire type, kind)`` for the named fields the message type declares
    as singular scalars; None if one of them is declared some other way (repeated, message,
    an unhandled type): then the generic decoder is used for the whole channel."""
    out: dict[str, tuple[int, int, str]] = {}
    fields = descriptor.fields_by_name  # type: ignore[attr-defined]
    for name in names:
        f = fields.get(name)
        if f is None:
            continue
        if f.is_repeated or f.type not in _KIND:
            return None
        wt, kind = _KIND[f.type]
        out[name] = (f.number, wt, kind)
    return out


def read_varint(v: Views, pos: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Varints at ``pos``: (values as uint64, byte lengths); length 0 marks a bad varint."""
    b0 = v.u8[np.minimum(pos, v.n - 1)]
    if pos.size and bool((b0 < 0x80).all()):
        return b0.astype(np.uint64), np.ones(pos.shape, dtype=np.int64)
    value = np.zeros(pos.shape, dtype=np.uint64)
    length = np.zeros(pos.shape, dtype=np.int64)
    going = np.ones(pos.shape, dtype=bool)
    for k in range(10):
        p = pos + k
        b = v.u8[np.minimum(p, v.n - 1)].astype(np.uint64)
        ok = going & (p < limit)
        value[ok] |= (b[ok] & np.uint64(0x7F)) << np.uint64(7 * k)
        ends = ok & (b < 0x80)
        length[ends] = k + 1
        going &= ~ends & ok
        if not going.any():
            break
    return value, length


def decode_flat(
    v: Views,
    start: np.ndarray,
    end: np.ndarray,
    fields: dict[str, tuple[int, int, str]],
) -> tuple[dict[str, Column], np.ndarray]:
    """Decode the messages ``buf[start[i]:end[i]]``; returns columns and the ``bad`` mask."""
    n = start.size
    cols: dict[str, Column] = {}
    by_number: dict[int, tuple[str, int, str]] = {}
    for name, (num, want, kind) in fields.items():
        dtype = {"f64": np.float64, "f32": np.float64, "bool": np.bool_, "bytes": np.int64}.get(
            kind, np.uint64 if kind in ("u64", "uvarint", "u32") else np.int64
        )
        cols[name] = Column(
            np.zeros(n, dtype=dtype),
            np.zeros(n, dtype=bool),
            np.zeros(n, dtype=np.int64) if kind == "bytes" else None,
        )
        by_number[num] = (name, want, kind)
    bad = np.zeros(n, dtype=bool)
    pos = start.astype(np.int64).copy()
    end = end.astype(np.int64)
    for _ in range(10_000):
        act = np.flatnonzero((pos < end) & ~bad)
        if act.size == 0:
            break
        p, lim = pos[act], end[act]
        tag, tl = read_varint(v, p, lim)
        bad_here: np.ndarray = tl == 0
        p = p + tl
        fnum: np.ndarray = (tag >> np.uint64(3)).astype(np.int64)
        wt: np.ndarray = (tag & np.uint64(7)).astype(np.int64)
        newp: np.ndarray = np.empty_like(p)
        # skip/measure by wire type
        m0 = np.equal(wt, 0)
        m1 = np.equal(wt, 1)
        m2 = np.equal(wt, 2)
        m5 = np.equal(wt, 5)
        bad_here |= ~(m0 | m1 | m2 | m5) | (fnum == 0)
        vals = np.zeros(p.shape, dtype=np.uint64)
        slen = np.zeros(p.shape, dtype=np.int64)
        if m0.any():
            val, ln = read_varint(v, p[m0], lim[m0])
            vals[m0] = val
            newp[m0] = p[m0] + ln
            bad_here[np.flatnonzero(m0)[ln == 0]] = True
        if m1.any():
            vals[m1] = v.u64[np.minimum(p[m1], v.n - 8)]
            newp[m1] = p[m1] + 8
        if m5.any():
            vals[m5] = v.u32[np.minimum(p[m5], v.n - 4)]
            newp[m5] = p[m5] + 4
        if m2.any():
            ln_val, ln = read_varint(v, p[m2], lim[m2])
            slen[m2] = ln_val.astype(np.int64)
            newp[m2] = p[m2] + ln + ln_val.astype(np.int64)
            vals[m2] = (p[m2] + ln).astype(np.uint64)
            bad_here[np.flatnonzero(m2)[(ln == 0) | (ln_val > np.uint64(1 << 40))]] = True
        bad_here |= newp > lim
        for num, (name, want_wt, kind) in by_number.items():
            m = (fnum == num) & ~bad_here
            if not m.any():
                continue
            wrong = m & (wt != want_wt)
            if wrong.any():
                bad_here |= wrong
                m &= ~wrong
            rows = act[m]
            col = cols[name]
            raw = vals[m]
            if kind == "f64":
                col.values[rows] = raw.view(np.float64)
            elif kind == "f32":
                col.values[rows] = raw.astype(np.uint32).view(np.float32).astype(np.float64)
            elif kind in ("i64", "varint"):
                col.values[rows] = raw.view(np.int64)
            elif kind == "varint32" or kind == "i32":
                col.values[rows] = raw.astype(np.uint32).view(np.int32).astype(np.int64)
            elif kind in ("u64", "uvarint", "u32"):
                col.values[rows] = raw
            elif kind == "zigzag":
                col.values[rows] = (raw >> np.uint64(1)).view(np.int64) ^ -(
                    raw & np.uint64(1)
                ).view(np.int64)
            elif kind == "bool":
                col.values[rows] = raw != 0
            else:  # bytes
                col.values[rows] = raw.view(np.int64)
                assert col.length is not None
                col.length[rows] = slen[m]
            col.present[rows] = True
        bad[act[bad_here]] = True
        pos[act] = np.where(bad_here, end[act], newp)
    return cols, bad


def bytes_equal(v: Views, start: np.ndarray, length: np.ndarray, expected: bytes) -> np.ndarray:
    """Vectorized ``buf[start:start+length] == expected``, 8 bytes at a time."""
    ok: np.ndarray = length == len(expected)
    if not ok.any():
        return ok
    s = start[ok]
    good = np.ones(s.shape, dtype=bool)
    padded = expected + bytes(-len(expected) % 8)
    for j in range(0, len(expected), 8):
        want = int.from_bytes(padded[j : j + 8], "little")
        r = len(expected) - j
        got = v.u64[np.minimum(s + j, v.n - 8)]
        if r < 8:
            got = got & np.uint64((1 << (8 * r)) - 1)
        good &= got == np.uint64(want)
    ok[np.flatnonzero(ok)[~good]] = False
    return ok


# -- fixed-layout fast path ------------------------------------------------------------------
# Messages of one channel written by one producer nearly always share a layout: the same
# fields in the same order with the same lengths. The layout of one message, parsed in plain
# Python, is a template; every message of the same length whose structural bytes (tags,
# string lengths, varint continuation bits) match the template parses exactly the same way, so
# its values can be gathered at fixed offsets. Messages that do not match go to decode_flat.

Template = list[tuple[int, int, bytes, int, int]]  # (number, wire type, structure, at, len)


def _varint_at(data: bytes, i: int) -> tuple[int, int]:
    value, shift, j = 0, 0, i
    while True:
        if j >= len(data) or j - i >= 10:
            raise ValueError("bad varint")
        b = data[j]
        value |= (b & 0x7F) << shift
        j += 1
        if b < 0x80:
            return value, j
        shift += 7


def template_of(data: bytes) -> Template | None:
    """The layout of one message: per field occurrence, its number, wire type, the bytes
    that fix the structure (tag, and length prefix for strings), and where its value is."""
    out: Template = []
    i = 0
    try:
        while i < len(data):
            start = i
            tag, i = _varint_at(data, i)
            wt = tag & 7
            if wt == 0:
                _, j = _varint_at(data, i)
                out.append((tag >> 3, 0, data[start:i], i, j - i))
                i = j
            elif wt == 1:
                out.append((tag >> 3, 1, data[start:i], i, 8))
                i += 8
            elif wt == 5:
                out.append((tag >> 3, 5, data[start:i], i, 4))
                i += 4
            elif wt == 2:
                n, j = _varint_at(data, i)
                out.append((tag >> 3, 2, data[start:j], j, n))
                i = j + n
            else:
                return None
        if i != len(data):
            return None
    except ValueError:
        return None
    return out


def new_columns(n: int, fields: dict[str, tuple[int, int, str]]) -> dict[str, Column]:
    cols: dict[str, Column] = {}
    for name, (_num, _wt, kind) in fields.items():
        dtype = {"f64": np.float64, "f32": np.float64, "bool": np.bool_, "bytes": np.int64}.get(
            kind, np.uint64 if kind in ("u64", "uvarint", "u32") else np.int64
        )
        cols[name] = Column(
            np.zeros(n, dtype=dtype),
            np.zeros(n, dtype=bool),
            np.zeros(n, dtype=np.int64) if kind == "bytes" else None,
        )
    return cols


def decode_template(
    v: Views,
    start: np.ndarray,
    fields: dict[str, tuple[int, int, str]],
    template: Template,
    data: bytes,
    out: dict[str, Column],
    rows: np.ndarray,
) -> tuple[np.ndarray, dict[str, bytes]]:
    """Decode the messages at ``start`` (all ``len(data)`` long) that have the layout
    ``template`` of the message ``data``, and whose string fields hold the same bytes as
    ``data``'s: their values go to ``out`` at ``rows``. Returns the mask of messages that
    matched, and the string fields' contents (the same for every matched message)."""
    size = len(data)
    width = -(-size // 8) * 8
    by_number = {num: (name, wt, kind) for name, (num, wt, kind) in fields.items()}
    mask = bytearray(width)
    for _num, wt, structure, at, ln in template:
        for k in range(at - len(structure), at):
            mask[k] = 0xFF  # tags and length prefixes
        if wt == 2:
            for k in range(at, at + ln):
                mask[k] = 0xFF  # string contents: constant within a template
        elif wt == 0:
            for k in range(at, at + ln):
                mask[k] = 0x80  # a varint's length is fixed by its continuation bits
    want = np.frombuffer(data + bytes(width - size), dtype="<u8")
    m64 = np.frombuffer(bytes(mask), dtype="<u8")
    strided = np.lib.stride_tricks.as_strided(v.u8, shape=(v.n - width + 1, width), strides=(1, 1))
    block8 = strided[start]  # (n, width): each message's bytes
    block = block8.view("<u8")  # the same, 8 bytes at a time
    ok = np.ones(start.size, dtype=bool)
    for j in np.flatnonzero(m64).tolist():
        ok &= (block[:, j] & m64[j]) == (want[j] & m64[j])
    consts: dict[str, bytes] = {}
    sel = rows[ok]
    mine = block8[ok] if not ok.all() else block8
    for num, wt, _structure, at, ln in template:
        target = by_number.get(num)
        if target is None:
            continue
        name, want_wt, kind = target
        if want_wt != wt:
            return np.zeros(start.size, dtype=bool), {}
        col = out[name]
        if wt == 2:
            consts[name] = data[at : at + ln]
            col.present[sel] = True
            continue
        if wt == 1:
            raw = np.ascontiguousarray(mine[:, at : at + 8]).view("<u8").ravel()
        elif wt == 5:
            raw = np.ascontiguousarray(mine[:, at : at + 4]).view("<u4").ravel().astype(np.uint64)
        else:
            raw = np.zeros(mine.shape[0], dtype=np.uint64)
            for k in range(ln):
                raw |= (mine[:, at + k].astype(np.uint64) & np.uint64(0x7F)) << np.uint64(7 * k)
        _store(col, kind, raw, sel)
        col.present[sel] = True
    return ok, consts


def _store(col: Column, kind: str, raw: np.ndarray, rows: slice | np.ndarray) -> None:
    if kind == "f64":
        col.values[rows] = raw.view(np.float64)
    elif kind == "f32":
        col.values[rows] = raw.astype(np.uint32).view(np.float32).astype(np.float64)
    elif kind in ("i64", "varint", "bytes"):
        col.values[rows] = raw.view(np.int64)
    elif kind in ("varint32", "i32"):
        col.values[rows] = raw.astype(np.uint32).view(np.int32).astype(np.int64)
    elif kind in ("u64", "uvarint", "u32"):
        col.values[rows] = raw
    elif kind == "zigzag":
        col.values[rows] = (raw >> np.uint64(1)).view(np.int64) ^ -(raw & np.uint64(1)).view(
            np.int64
        )
    else:  # bool
        col.values[rows] = raw != 0
