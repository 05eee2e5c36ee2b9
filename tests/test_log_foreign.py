"""Logs written by another producer, with plain ``mcap`` + protobuf, following
docs/log-format.md: other field numbers and types, other chunk sizes and compression, topics
interleaved differently, fields out of order on the wire, no message indexes. The reader
must load them exactly (bulk path where it can, the generic decoder where it cannot)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import synthetic_agent as synthetic
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.writer import CompressionType, IndexType, Writer

from bbs_replay import MemorySink, seconds
from bbs_replay.runlog import from_memory
from recorders.reader import load

F = descriptor_pb2.FieldDescriptorProto

# A robot's own schema: same message and field names as docs/log-format.md, other numbers,
# varint integers instead of sfixed64, uint32 n_live, strings first.
VOTE_FIELDS = [("behavior", 1, F.TYPE_STRING), ("effector", 2, F.TYPE_STRING),
               ("arrival_ns", 3, F.TYPE_INT64), ("cast_ns", 4, F.TYPE_INT64),
               ("value", 5, F.TYPE_DOUBLE), ("priority", 6, F.TYPE_DOUBLE),
               ("lifetime_ns", 7, F.TYPE_INT64), ("seq", 8, F.TYPE_UINT64)]  # fmt: skip
OUTPUT_FIELDS = [("effector", 1, F.TYPE_STRING), ("t_ns", 2, F.TYPE_INT64),
                 ("value", 3, F.TYPE_DOUBLE), ("mode", 4, F.TYPE_ENUM),
                 ("n_live", 5, F.TYPE_UINT32), ("winner", 6, F.TYPE_STRING),
                 ("clamped", 7, F.TYPE_BOOL)]  # fmt: skip
EVENT_FIELDS = [("t_ns", 1, F.TYPE_INT64), ("kind", 2, F.TYPE_STRING),
                ("component", 3, F.TYPE_STRING), ("detail", 4, F.TYPE_STRING)]  # fmt: skip


def robot_schema() -> tuple[descriptor_pb2.FileDescriptorProto, dict[str, Any]]:
    fd = descriptor_pb2.FileDescriptorProto(name="robot/bbs.proto", package="bbs.v1",
                                            syntax="proto3")  # fmt: skip
    for name, fields in (("Vote", VOTE_FIELDS), ("EffectorOutput", OUTPUT_FIELDS),
                         ("Event", EVENT_FIELDS)):  # fmt: skip
        m = fd.message_type.add(name=name)
        if name == "EffectorOutput":
            e = m.enum_type.add(name="Mode")
            for i, v in enumerate(["MODE_UNSPECIFIED", "FUSED", "OVERRIDE", "FALLBACK", "IDLE"]):
                e.value.add(name=v, number=i)
        for fname, num, ftype in fields:
            f = m.field.add(name=fname, number=num, type=ftype, label=F.LABEL_OPTIONAL)  # type: ignore[arg-type]
            if ftype == F.TYPE_ENUM:
                f.type_name = ".bbs.v1.EffectorOutput.Mode"
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fd)
    classes = {
        n: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"bbs.v1.{n}"))
        for n in ("Vote", "EffectorOutput", "Event")
    }
    return fd, classes


def write_foreign(
    path: Path, mem: MemorySink, *, compression: CompressionType, chunk_size: int,
    message_indexes: bool, split_fields: bool,
) -> None:  # fmt: skip
    fd, cls = robot_schema()
    fds = descriptor_pb2.FileDescriptorSet(file=[fd]).SerializeToString()
    index = IndexType.ALL if message_indexes else IndexType.ALL & ~IndexType.MESSAGE
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=compression, index_types=index,
                   repeat_channels=message_indexes)  # fmt: skip
        w.start(profile="", library="a robot")
        assert mem.run is not None
        w.add_metadata("bbs.run", {
            "format_version": "1", "package_version": "robot-7", "policy": mem.run.policy,
            "p_max": str(mem.run.p_max), "supersede": "true", "seed": str(mem.run.seed),
            "scenario": "", "agent": json.dumps(mem.run.agent),
            "duration_ns": str(mem.run.duration_ns),
        })  # fmt: skip
        schema = {n: w.register_schema(f"bbs.v1.{n}", "protobuf", fds) for n in cls}
        channels: dict[str, int] = {}

        def channel(topic: str, kind: str) -> int:
            if topic not in channels:
                channels[topic] = w.register_channel(topic, "protobuf", schema[kind])
            return channels[topic]

        # Interleave differently: per 100 ms slot, outputs first, then events, then votes
        # (each group in time order), rather than in event order.
        items: list[tuple[int, int, Any]] = []
        for o in mem.outputs:
            items.append((o.t_ns // 100_000_000, 0, o))
        for e in mem.events:
            items.append((e.t_ns // 100_000_000, 1, e))
        for v in mem.votes:
            items.append((v.arrival_ns // 100_000_000, 2, v))
        items.sort(key=lambda x: (x[0], x[1]))
        for _slot, kind, x in items:
            if kind == 0:
                msg = cls["EffectorOutput"](effector=x.effector, t_ns=x.t_ns, value=x.value,
                                            mode=int(x.mode), n_live=x.n_live,
                                            winner=x.winner or "", clamped=x.clamped)  # fmt: skip
                w.add_message(channel(f"/bbs/effectors/{x.effector}", "EffectorOutput"),
                              x.t_ns, msg.SerializeToString(), x.t_ns)  # fmt: skip
            elif kind == 1:
                msg = cls["Event"](t_ns=x.t_ns, kind=x.kind, component=x.component,
                                   detail=x.detail)  # fmt: skip
                w.add_message(channel("/bbs/events", "Event"), x.t_ns, msg.SerializeToString(),
                              x.t_ns)  # fmt: skip
            else:
                V = cls["Vote"]  # noqa: N806
                head = V(value=x.value, priority=x.priority, lifetime_ns=x.lifetime_ns,
                         seq=x.seq, cast_ns=x.cast_ns, arrival_ns=x.arrival_ns)  # fmt: skip
                names = V(behavior=x.behavior, effector=x.effector)
                if split_fields:  # numbers first, names after: out of order on the wire
                    data = head.SerializeToString() + names.SerializeToString()
                else:
                    head.MergeFrom(names)
                    data = head.SerializeToString()
                w.add_message(channel(f"/bbs/votes/{x.effector}/{x.behavior}", "Vote"),
                              x.arrival_ns, data, x.cast_ns)  # fmt: skip
        w.finish()


@pytest.mark.parametrize(
    ("compression", "chunk_size", "message_indexes", "split_fields"),
    [
        (CompressionType.LZ4, 2000, True, False),
        (CompressionType.NONE, 50_000, False, True),
        (CompressionType.ZSTD, 300, True, True),
    ],
    ids=["lz4-2KB-indexed", "none-50KB-no-index-split", "zstd-300B-split"],
)
def test_reader_loads_a_log_written_by_another_producer(
    tmp_path: Path, compression: CompressionType, chunk_size: int, message_indexes: bool,
    split_fields: bool,
) -> None:  # fmt: skip
    mem = MemorySink()
    synthetic.agent(11).run(seconds(15), seed=11, sinks=[mem])
    path = tmp_path / "robot.mcap"
    write_foreign(path, mem, compression=compression, chunk_size=chunk_size,
                  message_indexes=message_indexes, split_fields=split_fields)  # fmt: skip
    want = from_memory(mem)
    for bulk in (True, False):
        stats: dict[str, int] = {}
        got = load(path, bulk=bulk, stats=stats)
        total = got.votes.height + got.outputs.height
        if bulk:  # the bulk path is general: it takes (nearly) all of a foreign log too
            assert stats["bulk_rows"] >= 0.95 * total, stats
        else:
            assert stats["generic_rows"] == total
        assert got.votes.height == len(mem.votes) > 1000
        assert got.votes.equals(want.votes), bulk
        assert got.outputs.equals(want.outputs), bulk
        assert got.events.equals(want.events), bulk
        assert got.config.package_version == "robot-7"
        assert not got.recovered
