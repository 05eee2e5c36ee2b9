"""The reader's compiled decoder (recorders/wirekernel.py) against the numpy reference
(wire.decode_flat) on random flat messages: fields in random order, repeated and unknown
fields, every scalar kind, and mutated bytes (wrong wire types, cut varints, lengths past
the end). Both must agree on which messages are bad and, for the others, on every value's
bits; a string that is neither empty nor the expected name must be bad."""

from __future__ import annotations

import random
import struct
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool

from bbs_replay import layout
from recorders import wire, wirekernel
from recorders.reader import _KIND_CODES

FDP = descriptor_pb2.FieldDescriptorProto
# (name, number, type, what the column holds)
SCHEMAS = {
    "bbs": [
        ("value", 1, FDP.TYPE_DOUBLE, wirekernel.T_F64),
        ("priority", 2, FDP.TYPE_DOUBLE, wirekernel.T_F64),
        ("lifetime_ns", 3, FDP.TYPE_INT64, wirekernel.T_I64),
        ("seq", 4, FDP.TYPE_INT64, wirekernel.T_I64),
        ("effector", 5, FDP.TYPE_STRING, wirekernel.T_STR),
        ("behavior", 6, FDP.TYPE_STRING, wirekernel.T_STR),
    ],
    "stranger": [
        ("value", 9, FDP.TYPE_FLOAT, wirekernel.T_F64),
        ("priority", 2, FDP.TYPE_SINT64, wirekernel.T_F64),
        ("lifetime_ns", 70, FDP.TYPE_SINT32, wirekernel.T_I64),
        ("seq", 4, FDP.TYPE_UINT64, wirekernel.T_I64),
        ("arrival_ns", 5, FDP.TYPE_SFIXED64, wirekernel.T_I64),
        ("cast_ns", 6, FDP.TYPE_INT32, wirekernel.T_I64),
        ("clamped", 7, FDP.TYPE_BOOL, wirekernel.T_BOOL),
        ("n_live", 8, FDP.TYPE_FIXED32, wirekernel.T_I64),
        ("effector", 1, FDP.TYPE_STRING, wirekernel.T_STR),
        ("behavior", 3, FDP.TYPE_STRING, wirekernel.T_STR),
    ],
}
KIND_CODES = _KIND_CODES  # the reader's own table of wire.field_kinds' names to the kernel's
NAMES = {"effector": "speed", "behavior": "wander"}


def descriptor(fields: list[tuple[str, int, int, int]]) -> object:
    fp = descriptor_pb2.FileDescriptorProto(name="t.proto", package="t", syntax="proto3")
    m = fp.message_type.add(name="M")
    for name, num, typ, _t in fields:
        m.field.add(name=name, number=num, type=typ, label=FDP.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fp)
    return pool.FindMessageTypeByName("t.M")


def varint(x: int) -> bytes:
    """``x`` as protobuf writes it: a negative number as its 64-bit two's complement."""
    return layout.varint(x & (1 << 64) - 1)


def field(rng: random.Random, num: int, wt: int) -> bytes:
    tag = varint(num << 3 | wt)
    if wt == 0:
        values = [0, 1, 5, 127, 128, 300, 2**31, -1, -(2**40), 2**63, rng.getrandbits(64)]
        return tag + varint(rng.choice(values))
    if wt == 1:
        return tag + struct.pack("<Q", rng.getrandbits(64))
    if wt == 5:
        return tag + struct.pack("<I", rng.getrandbits(32))
    junk = bytes(rng.randrange(256) for _ in range(5))
    text = rng.choice([b"", b"speed", b"wander", b"wandex", b"spee", b"wanderer", junk])
    return tag + varint(len(text)) + text


def structure(
    rng: random.Random, fields: list[tuple[str, int, int, int]], kinds: dict[str, Any]
) -> list[tuple[int, int]]:
    """A message's fields in order, as (number, wire type)."""
    parts = []
    for name, num, _typ, _t in fields:
        for _ in range(rng.choice([0, 1, 1, 1, 2])):  # absent, once, repeated
            wt = kinds[name][1] if rng.random() < 0.97 else rng.choice([0, 1, 2, 5])
            parts.append((num, wt))
    for _ in range(rng.choice([0, 0, 1, 2])):  # unknown fields of every wire type
        parts.append((rng.choice([11, 12, 100, 2000]), rng.choice([0, 1, 2, 5])))
    rng.shuffle(parts)
    return parts


def message(rng: random.Random, parts: list[tuple[int, int]]) -> bytes:
    """A message of that structure, with fresh values (so messages of one structure and
    length differ in their varints' lengths, their strings, their values)."""
    data = bytearray(b"".join(field(rng, num, wt) for num, wt in parts))
    if data and rng.random() < 0.15:  # damage: a flipped byte or a cut
        if rng.random() < 0.5:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        else:
            del data[rng.randrange(len(data)) :]
    return bytes(data)


@pytest.mark.parametrize("schema", list(SCHEMAS))
def test_compiled_decoder_matches_the_numpy_reference(schema: str) -> None:
    fields = SCHEMAS[schema]
    kinds = wire.field_kinds(descriptor(fields), [f[0] for f in fields])
    assert kinds is not None
    rng = random.Random(7)
    # a handful of layouts repeated (the template path) and many one-offs (the parse)
    layouts = [structure(rng, fields, kinds) for _ in range(6)]
    datas = [message(rng, rng.choice(layouts) if rng.random() < 0.8 else structure(
        rng, fields, kinds)) for _ in range(6000)]  # fmt: skip
    buf = bytearray()
    offs = []
    for k, d in enumerate(datas):
        offs.append(len(buf))
        buf += struct.pack("<BQHIQQ", 5, 22 + len(d), 3, k, 1000 + k, 2000 + k) + d
    n_data = len(buf)
    arr = np.frombuffer(bytes(buf) + bytes(16), dtype=np.uint8).copy()
    off = np.array(offs, dtype=np.int64)
    m = off.size
    slots = [(f[0], f[3]) for f in fields]
    strs = [n for n, t in slots if t == wirekernel.T_STR]
    nums = [n for n, t in slots if t != wirekernel.T_STR]
    spec = np.zeros((1, len(slots), 3), dtype=np.int64)
    slot_of = np.full((1, 64), -1, dtype=np.int64)
    cand = np.zeros((1, len(slots), 2), dtype=np.int64)
    centry, cbytes = [], b""
    for j, (name, _t) in enumerate(slots):
        num, wt, kind = kinds[name]
        spec[0, j] = (num, wt, KIND_CODES[kind])
        if num < 64:
            slot_of[0, num] = j
        if name in NAMES:
            cand[0, j] = (len(centry), 1)
            centry.append((len(cbytes), len(NAMES[name])))
            cbytes += NAMES[name].encode()
    out = np.zeros((len(nums), m), dtype=np.uint64)
    sidx = np.full((len(strs), m), -1, dtype=np.int64)
    log_t, pub_t = np.zeros(m, np.int64), np.zeros(m, np.int64)
    bad = np.zeros(m, dtype=bool)
    orow = np.array([strs.index(n) if t == wirekernel.T_STR else nums.index(n)
                     for n, t in slots], dtype=np.int64)  # fmt: skip
    failed = wirekernel.decode_rows(
        arr, n_data, off, np.full(m, 3, np.int64), np.array([-1, -1, -1, 0]), spec, slot_of,
        np.array([t for _, t in slots], dtype=np.int64), orow, cand,
        np.array(centry, dtype=np.int64).reshape(-1, 2), np.frombuffer(cbytes, np.uint8),
        out, 0, sidx, 0, log_t, pub_t, bad,
    )  # fmt: skip
    assert failed == -1
    assert (log_t == 1000 + np.arange(m)).all() and (pub_t == 2000 + np.arange(m)).all()
    cols, want_bad = wire.decode_flat(wire.Views.of(arr), off + 31, off + 9 + 22 + np.array(
        [len(d) for d in datas]), kinds)  # fmt: skip
    for name in strs:  # a string the columns take: empty, or the expected name
        col = cols[name]
        assert col.length is not None
        for i in np.flatnonzero(col.present & (col.length > 0) & ~want_bad).tolist():
            got = bytes(arr[col.values[i] : col.values[i] + col.length[i]])
            if got != NAMES[name].encode():
                want_bad[i] = True
    for name, t in slots:  # an unsigned 64-bit value an int64 column cannot take: generic
        if t == wirekernel.T_I64 and kinds[name][2] in ("uvarint", "u64"):
            col = cols[name]
            want_bad |= col.present & (col.values.astype(np.uint64) >= np.uint64(1 << 63))
    assert 0.05 * m < want_bad.sum() < 0.95 * m  # both kinds of message are tested
    assert (bad == want_bad).all(), np.flatnonzero(bad != want_bad)[:10]
    good = ~bad
    for name, t in slots:
        if t == wirekernel.T_STR:
            got_s = sidx[strs.index(name)][good]
            col = cols[name]
            assert col.length is not None
            assert ((got_s == 0) == (col.present & (col.length > 0))[good]).all()
            continue
        ref = cols[name].values[good]
        if t == wirekernel.T_F64:
            want = ref.astype(np.float64).view(np.uint64)
        elif t == wirekernel.T_BOOL:
            want = (ref != 0).astype(np.uint64)
        else:
            want = ref.astype(np.int64).view(np.uint64)
        assert (out[nums.index(name)][good] == want).all(), name


def index_record(cid: int, entries: list[tuple[int, int]]) -> bytes:
    body = struct.pack("<HI", cid, 16 * len(entries)) + b"".join(
        struct.pack("<QQ", t, o) for t, o in entries
    )
    return struct.pack("<BQ", 0x07, len(body)) + body


def test_index_pass_reads_checks_and_orders_the_entries() -> None:
    """``index_rows``: each channel's entries in chunk order, every wanted entry in file order
    (whatever order the index lists them in), the unwanted channel checked but not read, and
    an index that is not one, of another channel, or pointing outside its chunk, reported."""
    rng = random.Random(3)
    data = bytearray(b"\0" * 8)
    p_ioff: list[int] = []
    p_cid: list[int] = []
    p_base: list[int] = []
    chunk_pairs = [0]
    want_order: list[tuple[int, int]] = []
    want_times: list[tuple[int, int, int]] = []
    base = 0
    for _chunk in range(5):
        n = rng.randrange(5, 40)
        offs = [40 * k + rng.randrange(0, 5) for k in range(n)]  # records >= 31 bytes apart
        chans = [rng.choice([1, 2, 3]) for _ in range(n)]
        for cid in (1, 2, 3):
            mine = [(1000 + o, o) for o, c in zip(offs, chans, strict=True) if c == cid]
            rng.shuffle(mine)  # an index in log-time order need not be in file order
            p_ioff.append(len(data))
            p_cid.append(cid)
            p_base.append(base)
            data += index_record(cid, mine)
        chunk_pairs.append(len(p_ioff))
        want_order += [(o + base, c) for o, c in zip(offs, chans, strict=True) if c != 3]
        want_times += [(o + base, c, 1000 + o) for o, c in zip(offs, chans, strict=True)]
        base += 40 * n + 40
    arr = np.frombuffer(bytes(data) + bytes(16), dtype=np.uint8)
    slot = np.array([{1: 0, 2: 1}.get(c, -1) for c in p_cid], dtype=np.int64)

    def run(ioff: list[int], cids: list[int], n_buf: int = base) -> tuple[Any, ...]:
        return tuple(wirekernel.index_rows(
            arr, np.array(ioff, np.int64), np.array(cids, np.int64), slot,
            np.array(p_base, np.int64), np.array(chunk_pairs, np.int64), 2, n_buf,
        ))  # fmt: skip

    err, _q, off, tim, seg, all_off, all_slot, ordered = run(p_ioff, p_cid)
    assert err == 0 and ordered
    assert [(int(o), [1, 2][s]) for o, s in zip(all_off, all_slot, strict=True)] == want_order
    for j, cid in enumerate((1, 2)):
        got = set(zip(off[seg[j] : seg[j + 1]].tolist(), tim[seg[j] : seg[j + 1]].tolist(),
                      strict=True))  # fmt: skip
        assert got == {(o, t) for o, c, t in want_times if c == cid}
    assert run([p_ioff[0] + 1, *p_ioff[1:]], p_cid)[:2] == (1, 0)  # no index record there
    assert run(p_ioff, [2, *p_cid[1:]])[:2] == (2, 0)  # an index of another channel
    assert not run(p_ioff, p_cid, n_buf=base - 200)[7]  # entries past the batch: not ordered
