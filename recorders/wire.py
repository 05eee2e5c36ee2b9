"""Protobuf wire-format decoding of flat messages: the fields a schema declares, and a
vectorized reference decoder.

:func:`field_kinds` reads the field numbers and types of the schema embedded in a file; the
reader's compiled pass (:mod:`recorders.wirekernel`) decodes with them. :func:`decode_flat`
is that pass's rules written in numpy, kept as the reference the tests check the compiled
pass against on random messages. It parses many small messages at once: one loop iteration per field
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
    FD.TYPE_UINT32: (0, "uvarint32"),
    FD.TYPE_SINT64: (0, "zigzag"),
    FD.TYPE_SINT32: (0, "zigzag32"),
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
            kind, np.uint64 if kind in ("u64", "uvarint", "uvarint32", "u32") else np.int64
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
                # a signalling NaN widens to a quiet one (as in any float -> double, upb's
                # too); numpy would warn about it
                with np.errstate(invalid="ignore"):
                    col.values[rows] = raw.astype(np.uint32).view(np.float32).astype(np.float64)
            elif kind in ("i64", "varint"):
                col.values[rows] = raw.view(np.int64)
            elif kind == "varint32" or kind == "i32":
                col.values[rows] = raw.astype(np.uint32).view(np.int32).astype(np.int64)
            elif kind in ("u64", "uvarint", "u32"):
                col.values[rows] = raw
            elif kind in ("zigzag", "zigzag32"):
                if kind == "zigzag32":  # protobuf keeps a 32-bit varint's low 32 bits
                    raw = raw & np.uint64(0xFFFFFFFF)
                col.values[rows] = (raw >> np.uint64(1)).view(np.int64) ^ -(
                    raw & np.uint64(1)
                ).view(np.int64)
            elif kind == "uvarint32":
                col.values[rows] = raw & np.uint64(0xFFFFFFFF)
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
