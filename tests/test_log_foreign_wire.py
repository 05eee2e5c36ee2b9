"""Logs a stranger's producer may write that the project's own writer never does: other
protobuf types for the fields, fields left out of the schema, messages the compiled pass
sends to the generic decoder. ``load()`` must give what protobuf itself decodes (here
``mcap_protobuf``'s decoder, the ground truth), or a one-line error naming the field."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import pytest
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory

from bbs_replay import layout
from bbs_replay.errors import LogError
from recorders.reader import load

F = descriptor_pb2.FieldDescriptorProto
AGENT = {"p_max": 100.0, "components": [
    {"name": "cruise", "kind": "behavior", "period_ns": 100_000_000, "phase_ns": 0,
     "jitter_ns": 0, "sensors": [], "latency_ns": 0, "on_fault": "disable", "enabled": True},
    {"name": "speed", "kind": "effector", "period_ns": 100_000_000, "phase_ns": 0,
     "jitter_ns": 0, "lo": -10.0, "hi": 10.0, "idle": {"rule": "hold", "value": 0.0}},
]}  # fmt: skip
VOTES, OUTPUTS = "/bbs/votes/speed/cruise", "/bbs/effectors/speed"


def varint(x: int) -> bytes:
    """``x`` as protobuf writes it: a negative number as its 64-bit two's complement."""
    return layout.varint(x & (1 << 64) - 1)


def tag(num: int, wt: int) -> bytes:
    return varint(num << 3 | wt)


def vi(num: int, x: int) -> bytes:
    return tag(num, 0) + varint(x)


def f64(num: int, x: float) -> bytes:
    return tag(num, 1) + struct.pack("<d", x)


def sf64(num: int, x: int) -> bytes:
    return tag(num, 1) + struct.pack("<q", x)


def text(num: int, s: str) -> bytes:
    b = s.encode()
    return tag(num, 2) + varint(len(b)) + b


def schema(vote: list[tuple[str, int, int]], output: list[tuple[str, int, int]]) -> bytes:
    fd = descriptor_pb2.FileDescriptorProto(name="robot/bbs.proto", package="bbs.v1",
                                            syntax="proto3")  # fmt: skip
    m = fd.message_type.add(name="Vote")
    for name, num, ft in vote:
        m.field.add(name=name, number=num, type=ft, label=F.LABEL_OPTIONAL)
    m = fd.message_type.add(name="EffectorOutput")
    e = m.enum_type.add(name="Mode")
    for i, v in enumerate(["MODE_UNSPECIFIED", "FUSED", "OVERRIDE", "FALLBACK", "IDLE"]):
        e.value.add(name=v, number=i)
    for name, num, ft in output:
        f = m.field.add(name=name, number=num, type=ft, label=F.LABEL_OPTIONAL)
        if ft == F.TYPE_ENUM:
            f.type_name = ".bbs.v1.EffectorOutput.Mode"
    return descriptor_pb2.FileDescriptorSet(file=[fd]).SerializeToString()


def write(path: Path, fds: bytes, msgs: list[tuple[str, str, int, bytes]]) -> Path:
    """``msgs``: ``(topic, message name, log time, data)``, publish time = log time."""
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="bbs", library="a stranger")
        w.add_metadata("bbs.run", {"format_version": "1", "policy": "weighted", "p_max": "100",
                                    "supersede": "true", "seed": "0",
                                    "agent": json.dumps(AGENT)})  # fmt: skip
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, name, t, data in msgs:
            if name not in schemas:
                schemas[name] = w.register_schema(name, "protobuf", fds)
            if topic not in channels:
                channels[topic] = w.register_channel(topic, "protobuf", schemas[name])
            w.add_message(channels[topic], log_time=t, data=data, publish_time=t)
        w.add_metadata("bbs.summary", {"interrupted": "false", "mission": "{}"})
        w.finish()
    return path


def truth(path: Path) -> list[Any]:
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [m for _s, _c, _r, m in reader.iter_decoded_messages()]


OUT_32 = [("value", 1, F.TYPE_DOUBLE), ("mode", 2, F.TYPE_ENUM), ("n_live", 3, F.TYPE_UINT32),
          ("t_ns", 7, F.TYPE_SINT32)]  # fmt: skip
VOTE_U64 = [("value", 1, F.TYPE_DOUBLE), ("priority", 2, F.TYPE_DOUBLE),
            ("lifetime_ns", 3, F.TYPE_UINT64), ("seq", 4, F.TYPE_INT64)]  # fmt: skip


def test_32_bit_varint_types_keep_their_low_32_bits_as_protobuf_does(tmp_path: Path) -> None:
    fds = schema(VOTE_U64, OUT_32)
    msgs = [
        (VOTES, "bbs.v1.Vote", 1, f64(1, 1.0) + f64(2, 1.0) + vi(3, 5) + vi(4, 0)),
        # uint32 n_live as the 10-byte varint of -1; sint32 t_ns with bit 33 set
        (OUTPUTS, "bbs.v1.EffectorOutput", 1001,
         f64(1, 1.0) + vi(2, 1) + vi(3, -1) + vi(7, (1 << 33) | 2002)),
        (OUTPUTS, "bbs.v1.EffectorOutput", 2001, f64(1, 1.0) + vi(2, 1) + vi(3, (1 << 32) + 3)),
    ]  # fmt: skip
    path = write(tmp_path / "u32.mcap", fds, msgs)
    want = truth(path)
    assert [want[1].n_live, want[1].t_ns, want[2].n_live] == [4294967295, 1001, 3]
    log = load(path)
    assert log.outputs["n_live"].to_list() == [4294967295, 3]
    assert log.outputs["t_ns"].to_list() == [1001, 2001]
    assert not log.problems


def test_a_uint64_beyond_int64_is_a_one_line_error_naming_the_field(tmp_path: Path) -> None:
    fds = schema(VOTE_U64, OUT_32)
    msgs = [(VOTES, "bbs.v1.Vote", 1, f64(1, 1.0) + f64(2, 1.0) + vi(3, 1 << 63) + vi(4, 0))]
    path = write(tmp_path / "u64.mcap", fds, msgs)
    assert truth(path)[0].lifetime_ns == 1 << 63
    with pytest.raises(LogError, match=r"lifetime_ns = 9223372036854775808 does not fit") as err:
        load(path)
    assert str(tmp_path / "u64.mcap") in str(err.value) and "\n" not in str(err.value)


def test_a_schema_without_the_optional_fields_loads_also_through_the_generic_decoder(
    tmp_path: Path,
) -> None:
    # no cast_ns/arrival_ns in the Vote, no t_ns/winner/clamped in the output: the times are
    # the records' (docs/log-format.md); a vote naming another behavior than its topic, and
    # an output with an unknown group field, go to the generic decoder
    vote_fields = [("value", 1, F.TYPE_DOUBLE), ("priority", 2, F.TYPE_DOUBLE),
                   ("lifetime_ns", 3, F.TYPE_SFIXED64), ("seq", 4, F.TYPE_SFIXED64),
                   ("behavior", 5, F.TYPE_STRING), ("effector", 6, F.TYPE_STRING)]  # fmt: skip
    out_fields = [("value", 1, F.TYPE_DOUBLE), ("mode", 2, F.TYPE_ENUM),
                  ("n_live", 3, F.TYPE_FIXED32), ("effector", 6, F.TYPE_STRING)]  # fmt: skip
    fds = schema(vote_fields, out_fields)

    def vote(value: float, seq: int, behavior: str = "cruise") -> bytes:
        return (f64(1, value) + f64(2, 1.0) + sf64(3, 500_000_000) + sf64(4, seq)
                + text(5, behavior) + text(6, "speed"))  # fmt: skip

    msgs = [
        (VOTES, "bbs.v1.Vote", 1, vote(0.5, 0)),
        (VOTES, "bbs.v1.Vote", 1001, vote(1.5, 1)),
        (VOTES, "bbs.v1.Vote", 2001, vote(3.0, 2, behavior="wander")),
        (OUTPUTS, "bbs.v1.EffectorOutput", 1001, f64(1, 1.0) + vi(2, 1)),
        (OUTPUTS, "bbs.v1.EffectorOutput", 2001,
         f64(1, 2.0) + vi(2, 1) + tag(3, 5) + struct.pack("<I", 1) + tag(9, 3) + tag(9, 4)),
    ]  # fmt: skip
    path = write(tmp_path / "lean.mcap", fds, msgs)
    assert len(truth(path)) == 5
    log = load(path)
    assert log.votes["arrival_ns"].to_list() == [1, 1001, 2001]
    assert log.votes["behavior"].to_list() == ["cruise", "cruise", "wander"]
    assert log.outputs["t_ns"].to_list() == [1001, 2001]
    assert log.outputs["value"].to_list() == [1.0, 2.0]
    assert log.outputs["n_live"].to_list() == [0, 1]
    assert log.outputs["clamped"].to_list() == [False, False]
    assert "topic_name" in {p.check for p in log.problems}  # the vote of 'wander'


@pytest.mark.parametrize("bad_tag", [
    bytes([0x89, 0x80, 0x80, 0x80, 0x80, 0x80, 0x00]),  # field 1, wire type 1, in 7 bytes
    varint((1 << 29) << 3 | 1),  # field number 2**29: past protobuf's largest
])  # fmt: skip
def test_a_tag_protobuf_calls_corrupt_is_refused_in_one_line(
    tmp_path: Path, bad_tag: bytes
) -> None:
    fds = schema(VOTE_U64, OUT_32)
    data = f64(1, 1.0) + f64(2, 1.0) + vi(3, 5) + vi(4, 0) + bad_tag + struct.pack("<d", 3.0)
    path = write(tmp_path / "tag.mcap", fds, [(VOTES, "bbs.v1.Vote", 1, data)])
    with pytest.raises(Exception, match="corrupt"):
        truth(path)  # protobuf's own decoder refuses it
    with pytest.raises(LogError, match="corrupt") as err:
        load(path)  # and so does load(), not a row with a made-up value
    assert "\n" not in str(err.value)
