"""A simulated run's log is a pure function of its inputs, down to the file's bytes: chunks
close by log time, never by wall time, so a busy machine cannot move their boundaries."""

from __future__ import annotations

import hashlib
import multiprocessing
import threading
from pathlib import Path

import pytest

from bbs_replay.sim import build, load_scenario
from recorders.recorder import McapRecorder


def _record(path: Path, seed: int) -> None:
    setup = build(load_scenario("default"), seed=seed)
    # a short flush interval: under wall-clock flushing every chunk boundary would move
    with McapRecorder(path, geometry=setup.world.geometry(), flush_interval_s=0.05) as rec:
        setup.agent.run(
            30_000_000_000, seed=setup.seed, sinks=[rec], world=setup.world,
            physics_period_ns=setup.physics_period_ns, scenario=setup.scenario.text,
        )  # fmt: skip


def _burn(stop: threading.Event) -> None:
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def _burn_process(seconds: float) -> None:
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        sum(i * i for i in range(10_000))


def test_two_recordings_of_one_seed_under_load_are_byte_identical(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context("spawn")
    burners = [ctx.Process(target=_burn_process, args=(20.0,)) for _ in range(2)]
    for p in burners:
        p.start()
    stop = threading.Event()
    burner = threading.Thread(target=_burn, args=(stop,))
    burner.start()
    try:
        paths = [tmp_path / f"run{i}.mcap" for i in range(3)]
        threads = [threading.Thread(target=_record, args=(p, 4)) for p in paths]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        stop.set()
        burner.join()
        for p in burners:
            p.terminate()
            p.join()
    digests = {hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}
    assert len(digests) == 1
    from mcap.reader import make_reader

    with paths[0].open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 100  # time-closed chunks


def test_hand_encoded_readings_are_upb_bytes() -> None:
    """The recorder's hand-written reading encoder writes what upb writes, bit for bit
    (defaults omitted, -0.0 kept, NaN payloads, negative ints, UTF-8, empty lists), and
    leaves what is not plain to upb."""
    import math
    import random

    from recorders.recorder import _reading_encoder
    from recorders.schemas import SchemaSet

    fields = {
        "d": "double", "i": "int64", "b": "bool", "s": "string", "rd": "repeated double",
        "ri": "repeated int64", "rs": "repeated string",
    }  # fmt: skip
    cls = SchemaSet({"probe": fields}).message_class("bbs.v1.sensors.Probe")
    enc = _reading_encoder(fields)
    rng = random.Random(17)
    doubles = [0.0, -0.0, 1.5, -2.25, math.inf, -math.inf, math.nan, 1e-310, 5e300]
    ints = [0, 1, -1, 127, 128, -(2**63), 2**63 - 1, 300]
    strings = ["", "a", "é", "boat/1", "水"]
    for _ in range(2000):
        data: dict[str, object] = {}
        for name, ftype in fields.items():
            if rng.random() < 0.3:
                continue
            pool: list[object] = {"double": doubles, "int64": ints, "bool": [True, False],
                                  "string": strings}[ftype.removeprefix("repeated ")]  # fmt: skip
            if ftype.startswith("repeated "):
                data[name] = [rng.choice(pool) for _ in range(rng.randint(0, 4))]
            else:
                data[name] = rng.choice(pool)
        assert enc(data) == cls(**data).SerializeToString(), data
    for odd in ({"d": 1}, {"i": True}, {"x": 1.0}, {"rd": (1.0,)}, {"s": "\ud800"}, {"d": None}):
        assert enc(odd) is None, odd


def test_generated_reading_encoders_are_upb_bytes() -> None:
    """The generated straight-line encoders (every declared field present, an all-double
    sensor packed at once) write upb's bytes too, and defer what they do not cover."""
    import math
    import random

    from recorders.recorder import _reading_encoder
    from recorders.schemas import SchemaSet

    schemas = {
        "mixed": {"d": "double", "i": "int64", "b": "bool", "s": "string",
                  "rd": "repeated double", "ri": "repeated int64", "rs": "repeated string"},
        "flat": {"x": "double", "y": "double", "z": "double"},
        "lists": {"a": "repeated double", "b": "repeated double"},
    }  # fmt: skip
    sets = SchemaSet(schemas)
    doubles = [0.0, -0.0, 1.5, -2.25, math.inf, math.nan, 1e-310, 5e300, 1, True, None]
    ints = [0, 1, -1, 127, 128, -(2**63), 2**63 - 1, 300, 2**63, True, 1.0]
    pools = {"double": doubles, "int64": ints, "bool": [True, False, 1],
             "string": ["", "a", "é", "水", "\ud800", 1]}  # fmt: skip
    rng = random.Random(23)
    for sensor, fields in schemas.items():
        cls = sets.message_class(sets.sensor_types[sensor])
        enc = _reading_encoder(fields)
        hits = 0
        for _ in range(3000):
            data: dict[str, object] = {}
            for name, ftype in fields.items():
                pool = pools[ftype.removeprefix("repeated ")]
                clean = [x for x in pool if type(x) is {"double": float, "int64": int,
                         "bool": bool, "string": str}[ftype.removeprefix("repeated ")]]  # fmt: skip
                pick = pool if rng.random() < 0.1 else clean
                if ftype.startswith("repeated "):
                    data[name] = [rng.choice(pick) for _ in range(rng.randint(0, 5))]
                else:
                    data[name] = rng.choice(pick)
            got = enc(data)
            try:
                want = cls(**data).SerializeToString()
            except (TypeError, ValueError):
                assert got is None, data
                continue
            assert got is None or got == want, data
            hits += got is not None
        assert hits > 500, (sensor, hits)  # the encoder, not upb, wrote most of them


def test_hand_written_chunk_records_are_mcaps() -> None:
    """The writer's Chunk and ChunkIndex records are ``mcap.records``' bytes."""
    import random

    from mcap.data_stream import RecordBuilder
    from mcap.records import Chunk, ChunkIndex

    from recorders.mcapio import _chunk_head, _chunk_index

    rng = random.Random(5)
    for _ in range(200):
        data = rng.randbytes(rng.randint(0, 40))
        comp = rng.choice(["", "zstd", "lz4"])
        t0, t1, size = (rng.randint(0, 2**64 - 1) for _ in range(3))
        crc = rng.randint(0, 2**32 - 1)
        rb = RecordBuilder()
        Chunk(message_start_time=t0, message_end_time=t1, uncompressed_size=size,
              uncompressed_crc=crc, compression=comp, data=data).write(rb)  # fmt: skip
        assert _chunk_head(t0, t1, size, crc, comp, len(data)) + data == rb.end()
        offsets = {
            rng.randint(1, 65535): rng.randint(0, 2**64 - 1) for _ in range(rng.randint(0, 6))
        }
        args = [rng.randint(0, 2**64 - 1) for _ in range(5)]
        ChunkIndex(
            message_start_time=args[0], message_end_time=args[1], chunk_start_offset=args[2],
            chunk_length=args[3], message_index_offsets=offsets, message_index_length=args[4],
            compression=comp, compressed_size=size, uncompressed_size=t0,
        ).write(rb)  # fmt: skip
        assert _chunk_index(*args[:4], offsets, args[4], comp, size, t0) == rb.end()


def test_the_log_clock_writer_writes_what_the_general_one_writes() -> None:
    """A simulated run's writer keeps less per message (``ChunkedWriter._add_*_log``); with
    closes by size and by hand only, it writes the general (wall clock) writer's bytes."""
    import io
    import random

    from recorders.mcapio import MESSAGE_HEADER, ChunkedWriter

    for trial in range(60):
        outs = []
        for clock in ("log", "wall"):
            r = random.Random(trial)
            f = io.BytesIO()
            w = ChunkedWriter(
                f, compression=r.choice(["zstd", "none"]), flush_clock=clock,
                chunk_size=r.choice([1024, 3000, 1 << 20]), flush_interval_s=1e12,
            )  # fmt: skip
            w.start("bbs", "test")
            sid = w.add_schema("s", "protobuf", b"x")
            chans = [w.add_channel(f"/t{i}", "protobuf", sid) for i in range(4)]
            t = 10**9
            for _ in range(r.randint(0, 400)):
                t += r.choice([0, 1, 10**6, -(10**3)])
                c, data = r.choice(chans), r.randbytes(r.randint(0, 200))
                op = r.random()
                if op < 0.4:
                    w.add_message(c, t, t + 1, data)
                elif op < 0.7:
                    w.add_record(c, t, MESSAGE_HEADER.pack(5, 22 + len(data), c, 0, t, t) + data)
                elif op < 0.95:
                    w.add_messages(t, [(c, data), (r.choice(chans), data[:9])])
                else:  # nothing, or data that is not bytes
                    w.add_messages(t, [(c, bytearray(data))] if op < 0.98 else [])
                if r.random() < 0.01:
                    w.close_chunk()
            w.finish()
            outs.append(f.getvalue())
        assert outs[0] == outs[1], trial


def test_a_world_codec_yielding_its_messages_records_the_same_bytes(tmp_path: Path) -> None:
    """The recorder adds a snapshot's messages in one call when the codec returns a list of
    known topics; a codec that yields them (any iterable) goes one by one: the same file."""
    import io
    from typing import Any

    from bbs_replay.worlds.canal import CODEC, CanalCodec

    class Yielding(CanalCodec):
        def encoder(self, message_class: Any) -> Any:
            inner = CODEC.encoder(message_class)

            class Enc:
                def scene(self, t_ns: int, geometry: Any) -> Any:
                    return inner.scene(t_ns, geometry)

                def encode(self, t_ns: int, snapshot: Any) -> Any:
                    yield from inner.encode(t_ns, snapshot)

            return Enc()

    files = []
    for codec in (CODEC, Yielding()):
        setup = build(load_scenario("harder"), seed=3)
        f = io.BytesIO()
        rec = McapRecorder(f, geometry=setup.world.geometry(), world=codec)
        setup.agent.run(
            20_000_000_000, seed=setup.seed, sinks=[rec], world=setup.world,
            physics_period_ns=setup.physics_period_ns, scenario=setup.scenario.text,
        )  # fmt: skip
        files.append(f.getvalue())
    assert files[0] == files[1]


@pytest.mark.parametrize("name", ["x\n", "1x", "a-b", "", "x y", 'x"', "é"])
def test_a_sensor_field_name_that_is_not_an_identifier_is_refused(name: str) -> None:
    from bbs_replay.errors import ConfigError
    from recorders.schemas import SchemaSet

    with pytest.raises(ConfigError, match="is not an identifier"):
        SchemaSet({"probe": {name: "double"}})
