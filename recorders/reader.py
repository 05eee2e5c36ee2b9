"""``load(path) -> RunLog``: a bbs MCAP log in columns (design §3).

Votes and outputs take the bulk path: chunks are decompressed in batches, the messages of
each vote/output channel are located through the message indexes (or, without them, by
walking the chunk records), and their protobuf payloads are decoded all at once with numpy
(:mod:`recorders.wire`), using the field numbers and types of the schema embedded in *the
file*, so logs from other producers (other field order or types, omitted defaults, other chunk
sizes and compression) take the same path. A message the vectorized decoder cannot decode
exactly, or whose self-described names disagree with its topic, is decoded by
``mcap_protobuf``'s generic decoder instead. Sensors, events and world state (a small share
of a log) use the generic decoder.

A truncated file (the writer died: no summary, no footer) is walked record by record; every
complete chunk is read, ``recovered`` is set and ``recovery_note`` says how much was read.
"""

from __future__ import annotations

import json
import mmap
import struct
import sys
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, overload

import numpy as np
import polars as pl
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.descriptor_pool import DescriptorPool
from mcap_protobuf.decoder import DecoderFactory

from bbs_replay.errors import LogError
from bbs_replay.logcheck import check_log, merge
from bbs_replay.runlog import (
    EVENT_SCHEMA,
    FORMAT_VERSION,
    OUTPUT_SCHEMA,
    VOTE_SCHEMA,
    Problem,
    RunConfig,
    RunLog,
)
from bbs_replay.worlds import WorldCodec, world_of

from . import wire, wirekernel
from .mcapio import (
    MESSAGE_DATA_AT,
    MESSAGE_LENGTH_AT,
    RECORD_HEADER_SIZE,
)
from .mcapscan import (
    Batch,
    Scan,
    corrupt_as_log_error,
    fresh,
    iter_batches,
    message_at,
    scan,
)
from .schemas import MODE_VALUES, OUTPUT_MESSAGE, VOTE_MESSAGE

VOTE_PREFIX = "/bbs/votes/"
OUTPUT_PREFIX = "/bbs/effectors/"
SENSOR_PREFIX = "/bbs/sensors/"
EVENTS_TOPIC = "/bbs/events"

_VOTE_FIELDS = VOTE_MESSAGE.names
_OUTPUT_FIELDS = OUTPUT_MESSAGE.names
#: the mode enum's names by number (``bbs.v1.EffectorOutput.Mode``, from ``records.Mode``)
MODE_NAMES = {num: name for name, num in MODE_VALUES}
_MODE_COUNT = max(MODE_NAMES) + 1


def load(path: str | Path, *, bulk: bool = True, stats: dict[str, int] | None = None) -> RunLog:
    """Read a bbs log. ``bulk=False`` decodes every message with the generic decoder (slow;
    for checking the bulk path). ``stats``, if given, receives how many vote/output messages
    each path decoded (``bulk_rows``, ``generic_rows``)."""
    # numba's start-up (0.15-0.2 s of Python, once per process) on a thread of its own from
    # the start, while the data CRC, the table's pages and the first batches' decompression
    # (which release the GIL) run; the first kernel call waits for it
    wirekernel.warm_up()
    s = scan(path)
    try:
        config = config_of(s)
        loader = _Loader(s, config, bulk)
        with corrupt_as_log_error(path):
            log = loader.run()
        if stats is not None:
            stats["generic_rows"] = loader.generic_rows
            stats["bulk_rows"] = log.votes.height + log.outputs.height - loader.generic_rows
        return log
    finally:
        s.close()


def load_scanned(s: Scan, *, bulk: bool = True) -> RunLog:
    """:func:`load` on a file already scanned (the caller closes ``s``)."""
    config = config_of(s)
    with corrupt_as_log_error(s.path):
        return _Loader(s, config, bulk).run()


def read_config(path: str | Path) -> tuple[RunConfig, Scan]:
    """The run configuration and the scan (caller closes it); LogError if not a bbs log."""
    s = scan(path)
    try:
        return config_of(s), s
    except LogError:
        s.close()
        raise


def config_of(s: Scan) -> RunConfig:
    """The typed ``bbs.run`` metadata of a scanned file (a LogError if it is not a bbs log)."""
    md = s.metadata.get("bbs.run")
    if md is None:
        raise LogError(f"{s.path}: an MCAP file but not a bbs log (no bbs.run metadata)")
    version = md.get("format_version", "")
    try:
        newer = int(version) > int(FORMAT_VERSION)
    except ValueError:
        raise LogError(f"{s.path}: bbs.run format_version {version!r} is not a number") from None
    if newer:
        raise LogError(
            f"{s.path}: log format version {version} is newer than this bbs-replay reads "
            f"({FORMAT_VERSION}); upgrade bbs-replay"
        )
    return RunConfig.from_metadata(md, source=s.path)


def world_geometry(s: Scan) -> Any:
    """The static world geometry of the ``bbs.world`` metadata (None if absent or not JSON)."""
    if "bbs.world" not in s.metadata:
        return None
    try:
        return json.loads(s.metadata["bbs.world"].get("geometry", "null"))
    except json.JSONDecodeError:
        return None


def recovery_note(s: Scan, messages: int) -> str:
    if s.cut_in == "summary":
        return (f"recovered {len(s.chunks)} chunks, {messages} messages; the file ends in its "
                f"summary section at byte {s.size} (the data section is complete)")  # fmt: skip
    where = (
        f"the file ends mid-{s.cut_in} at byte {s.cut_at}"
        if s.cut_in
        else f"the file ends at byte {s.cut_at} with no summary or footer"
    )
    return f"recovered {len(s.chunks)} of ? chunks, {messages} messages; {where}"


def scan_problems(s: Scan) -> list[Problem]:
    """The file's damage and truncation as problems (``bbs doctor``), counted per check."""
    out = [Problem(d.check, 1, d.note) for d in s.damage]
    if s.truncated:
        out.append(Problem("recovered", 1, "the file has no valid footer: only its complete "
                           "chunks were read"))  # fmt: skip
    return merge(out)


class _Loader:
    def __init__(self, s: Scan, config: RunConfig, bulk: bool) -> None:
        self.s, self.config, self.bulk = s, config, bulk
        self.factory = DecoderFactory()
        self._decoders: dict[int, Callable[[bytes], Any] | None] = {}
        self._pools: dict[int, Any] = {}
        self.vote_ch: dict[int, tuple[str, str]] = {}
        self.out_ch: dict[int, str] = {}
        self.other_ch: dict[int, str] = {}
        self.world: WorldCodec = world_of(ch.topic for ch in s.channels.values())
        world_topics = set(self.world.read_topics)
        for cid, ch in s.channels.items():
            t = ch.topic
            if t.startswith(VOTE_PREFIX) and t.count("/") == 4:
                eff, beh = t[len(VOTE_PREFIX) :].split("/")
                self.vote_ch[cid] = (eff, beh)
            elif t.startswith(OUTPUT_PREFIX) and t.count("/") == 3:
                self.out_ch[cid] = t[len(OUTPUT_PREFIX) :]
            elif t.startswith(SENSOR_PREFIX) or t == EVENTS_TOPIC or t in world_topics:
                self.other_ch[cid] = t
        behaviors = {b for _, b in self.vote_ch.values()} | set(config.behavior_names())
        self.winner_names = sorted(behaviors)
        self.vote_table = _Table(
            [n for n, t in _VOTE_SLOTS if t != wirekernel.T_STR], ["effector", "behavior"],
            self._count(self.vote_ch),
        )
        self.output_table = _Table(
            [n for n, t in _OUTPUT_SLOTS if t != wirekernel.T_STR], ["effector", "winner"],
            self._count(self.out_ch),
        )
        self._plans: dict[str, _Plan] = {}
        self.others: dict[int, list[tuple[int, bytes]]] = {c: [] for c in self.other_ch}
        self.messages = 0
        self.generic_rows = 0
        # each name is coded once: votes and outputs share the effector and behavior tables
        # (a winner is a behavior); a mode's code is its enum number
        effectors, behaviors_ = _Names(), _Names()
        modes = _Names()
        for k in range(_MODE_COUNT):
            modes.code(MODE_NAMES.get(k, f"MODE_{k}"))
        self.names = {
            "effector": effectors, "behavior": behaviors_, "out_effector": effectors,
            "winner": behaviors_, "mode": modes,
        }  # fmt: skip
        # each table's name columns and the names they are coded into
        self.vote_names = {"effector": effectors, "behavior": behaviors_}
        self.output_names = {"effector": effectors, "winner": behaviors_, "mode": modes}
        self.problems: list[Problem] = []
        self.used: dict[str, set[int]] = {"vote_effector": set(), "vote_behavior": set(),
                                          "output_effector": set()}  # name codes, for checks
        self._mode_names: dict[int, dict[int, str]] = {}
        self._sidx: dict[str, np.ndarray] = {}

    def _count(self, chans: Mapping[int, Any]) -> int:
        """How many messages the summary's statistics count on ``chans`` (0 without them)."""
        st = self.s.statistics
        if st is None or self.s.walked:
            return 0
        counts = st.channel_message_counts or {}
        # no more records than the chunks' declared bytes hold (a record is at least
        # MESSAGE_DATA_AT bytes)
        room = sum(c.uncompressed_size for c in self.s.chunks) // MESSAGE_DATA_AT
        return max(0, min(room, sum(int(counts.get(c, 0)) for c in chans)))

    def problem(self, check: str, count: int, example: str) -> None:
        if count:
            self.problems.append(Problem(check, int(count), example))

    def mode_names(self, cid: int) -> dict[int, str]:
        """The Mode enum's names by number, as the channel's own schema declares them (the
        contract's when the schema has no such enum); a schema that names a number
        differently is a ``mode_enum`` problem."""
        if cid not in self._mode_names:
            names = dict(MODE_NAMES)
            desc = self.descriptor(cid)
            fd = desc.fields_by_name.get("mode") if desc is not None else None
            if fd is not None and fd.enum_type is not None:
                names = {v.number: v.name for v in fd.enum_type.values}
                differ = [k for k, n in names.items() if k in MODE_NAMES and MODE_NAMES[k] != n]
                if differ:
                    k = differ[0]
                    self.problem("mode_enum", 1, f"{self.s.channels[cid].topic}: the schema "
                                 f"names {k} {names[k]}, the contract {MODE_NAMES[k]}")  # fmt: skip
            self._mode_names[cid] = names
        return self._mode_names[cid]

    # -- schemas and decoders
    def decoder(self, cid: int) -> Callable[[bytes], Any]:
        if cid not in self._decoders:
            ch = self.s.channels[cid]
            schema = self.s.schemas.get(ch.schema_id)
            try:
                dec = self.factory.decoder_for(ch.message_encoding, schema)
            except Exception as err:
                raise LogError(f"{self.s.path}: schema of {ch.topic} is unreadable: {err}") from err
            self._decoders[cid] = dec
        dec = self._decoders[cid]
        if dec is None:
            ch = self.s.channels[cid]
            raise LogError(
                f"{self.s.path}: topic {ch.topic} is not protobuf with a schema "
                f"(encoding {ch.message_encoding!r}); a bbs log needs protobuf"
            )
        return dec

    def descriptor(self, cid: int) -> Any:
        ch = self.s.channels[cid]
        schema = self.s.schemas.get(ch.schema_id)
        if schema is None or schema.encoding != "protobuf" or ch.message_encoding != "protobuf":
            return None
        if schema.id not in self._pools:
            try:
                fds = FileDescriptorSet.FromString(schema.data)
                pool = DescriptorPool()
                pending = {fd.name: fd for fd in fds.file}

                def add(name: str) -> None:
                    fd = pending.pop(name, None)
                    if fd is None:
                        return
                    for dep in fd.dependency:
                        add(dep)
                    pool.Add(fd)

                while pending:
                    add(next(iter(pending)))
                self._pools[schema.id] = pool.FindMessageTypeByName(schema.name)
            except Exception:
                self._pools[schema.id] = None
        return self._pools[schema.id]

    # -- the pass over the file
    def run(self) -> RunLog:
        s = self.s
        wanted = set(self.vote_ch) | set(self.out_ch) | set(self.other_ch)
        batches = iter_batches(s, None if s.truncated else wanted, reuse=True)
        # one batch at a time: the last one is let go before the next is decompressed (a
        # loop variable would hold it, and its buffer, while the generator builds the next)
        while self._take(next(batches, None)):
            pass
        return self._result()

    def _take(self, batch: Batch | None) -> bool:
        if batch is None:
            return False
        if self.s.truncated:
            self.messages += sum(len(o) for o in batch.offsets.values())
        v0, o0 = self.vote_table.n, self.output_table.n
        self._votes(batch)
        self.vote_table.names_ahead(self.vote_names, VOTE_SCHEMA, v0)
        self._outputs(batch)
        self.output_table.names_ahead(self.output_names, OUTPUT_SCHEMA, o0)
        for cid in self.other_ch:
            offs = batch.offsets.get(cid)
            if offs is None:
                continue
            raw = batch.raw
            for off in offs.tolist():
                self.others[cid].append(message_at(raw, off))
        return True

    def _rows(self, batch: Batch, chans: Mapping[int, Any]) -> tuple[np.ndarray, np.ndarray]:
        """The record offsets and channels of one batch's messages of ``chans``, in file
        order."""
        if batch.order is not None:  # known: this kind's rows of it
            all_off, all_cid = batch.order
            want = np.zeros(max(chans, default=0) + 1, dtype=bool)
            want[list(chans)] = True
            picked: tuple[np.ndarray, np.ndarray] = wirekernel.pick_rows(all_off, all_cid, want)
            return picked
        offs, cids = [], []
        for c in chans:
            o = batch.offsets.get(c)
            if o is not None and o.size:
                offs.append(o)
                cids.append(np.full(o.size, c, dtype=np.int64))
        if not offs:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        if len(offs) == 1:
            return offs[0], cids[0]
        off: np.ndarray = np.concatenate(offs)
        cid: np.ndarray = np.concatenate(cids)
        if (np.diff(off) < 0).any():
            order = np.argsort(off, kind="stable")
            off, cid = off[order], cid[order]
        return off, cid

    def _plan(self, kind: str) -> _Plan:
        """The compiled decoder's tables for votes or outputs (once per load)."""
        plan = self._plans.get(kind)
        if plan is not None:
            return plan
        if kind == "vote":
            chans: Mapping[int, Any] = self.vote_ch
            slots = _VOTE_SLOTS

            def names_of(c: int, name: str) -> list[str]:
                e, b = self.vote_ch[c]
                return [e] if name == "effector" else [b]
        else:
            chans = self.out_ch
            slots = _OUTPUT_SLOTS

            def names_of(c: int, name: str) -> list[str]:
                return [self.out_ch[c]] if name == "effector" else self.winner_names

        field_names = [n for n, _ in slots if n]
        top = max(chans, default=0) + 1
        chan_k = np.full(top, -1, dtype=np.int64)
        specs: list[np.ndarray] = []
        cands: list[np.ndarray] = []
        centry: list[tuple[int, int]] = []
        cbytes = bytearray()
        for c in sorted(chans):
            desc = self.descriptor(c) if self.bulk else None
            kinds = wire.field_kinds(desc, field_names) if desc is not None else None
            spec = np.zeros((len(slots), 3), dtype=np.int64)
            cand = np.zeros((len(slots), 2), dtype=np.int64)
            usable = kinds is not None
            for j, (name, tgt) in enumerate(slots):
                if kinds is None or name not in kinds:
                    continue
                num, wt, kname = kinds[name]
                code = _KIND_CODES[kname]
                if (tgt == wirekernel.T_STR) != (code == wirekernel.BYTES) or (
                    tgt in (wirekernel.T_I64, wirekernel.T_BOOL)
                    and code in (wirekernel.F64, wirekernel.F32)
                ):
                    usable = False  # a field declared as another kind: the generic decoder
                    break
                spec[j] = (num, wt, code)
            if not usable:
                continue
            for j, (name, tgt) in enumerate(slots):
                if tgt != wirekernel.T_STR:
                    continue
                cand[j] = (len(centry), 0)
                for text in names_of(c, name):
                    raw = text.encode()
                    centry.append((len(cbytes), len(raw)))
                    cbytes += raw
                    cand[j, 1] += 1
            chan_k[c] = len(specs)
            specs.append(spec)
            cands.append(cand)
        k = max(1, len(specs))
        spec_all = np.stack(specs) if specs else np.zeros((k, len(slots), 3), np.int64)
        slot_of = np.full((k, 64), -1, dtype=np.int64)
        for r in range(len(specs)):
            for j in range(len(slots)):
                num = int(spec_all[r, j, 0])
                if 0 < num < 64:
                    slot_of[r, num] = j
        plan = _Plan(
            chan_k=chan_k,
            spec=spec_all,
            slot_of=slot_of,
            tgt=np.array([t for _, t in slots], dtype=np.int64),
            cand=np.stack(cands) if cands else np.zeros((k, len(slots), 2), np.int64),
            centry=np.array(centry, dtype=np.int64).reshape(-1, 2),
            cbytes=np.frombuffer(bytes(cbytes) + b"\0", dtype=np.uint8),
        )
        self._plans[kind] = plan
        return plan

    def _bulk(
        self, batch: Batch, kind: str, off: np.ndarray, cid: np.ndarray, table: _Table
    ) -> tuple[int, dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
        """Decode one batch's rows into ``table`` (the compiled pass): the first row's
        index in the table, the string columns' matched names (per batch), the ``bad``
        mask (rows for the generic decoder) and the records' log and publish times."""
        plan = self._plan(kind)
        m = off.size
        at = table.reserve(m)
        slots = _VOTE_SLOTS if kind == "vote" else _OUTPUT_SLOTS
        strs = [n for n, t in slots if t == wirekernel.T_STR]
        orow = np.array([strs.index(n) if t == wirekernel.T_STR else table.numeric[n]
                         for n, t in slots], dtype=np.int64)  # fmt: skip
        # the matched names' block, reused from batch to batch (the last batch's is used
        # up before this one is decoded). Why: a fresh one in every batch cost its pages'
        # faults each time (about 0.01 s of the benchmark log's load())
        flat = self._sidx.get(kind)
        if flat is None or flat.size < len(strs) * m:
            flat = self._sidx[kind] = np.empty(len(strs) * m, dtype=np.int64)
        sidx = flat[: len(strs) * m].reshape(len(strs), m)
        sidx.fill(-1)  # bad rows: none
        log_t = np.empty(m, dtype=np.int64)
        pub_t = np.empty(m, dtype=np.int64)
        bad = np.zeros(m, dtype=bool)
        failed = wirekernel.decode_batch(
            batch.buf, len(batch.raw) - 16, off, cid, plan.chan_k, plan.spec, plan.slot_of,
            plan.tgt, orow, plan.cand, plan.centry, plan.cbytes, table.block, at, sidx, log_t,
            pub_t, bad,
        )  # fmt: skip
        if failed >= 0:
            raise LogError(f"{self.s.path}: corrupt MCAP: a message index points at no message")
        return at, dict(zip(strs, sidx, strict=True)), bad, log_t, pub_t

    def _generic(self, batch: Batch, c: int, off: int) -> Any:
        """The message of the record at ``off``, by the generic decoder, as a ``_Fields``."""
        (length,) = struct.unpack_from("<Q", batch.raw, off + MESSAGE_LENGTH_AT)
        msg = self.decoder(c)(
            bytes(batch.raw[off + MESSAGE_DATA_AT : off + RECORD_HEADER_SIZE + length])
        )
        return _Fields(msg, self.s.path, self.s.channels[c].topic)

    def _finish(
        self, what: str, cid: np.ndarray, a: tuple[dict[int, int], np.ndarray, str],
        b: tuple[dict[int, int], np.ndarray, str] | None, own: np.ndarray, log_t: np.ndarray,
        cast: np.ndarray | None, pub_t: np.ndarray | None, bad: np.ndarray,
    ) -> int:  # fmt: skip
        """A decoded batch's name columns from the rows' channels (``a``, ``b``: per-channel
        codes, the column, the ``used`` set it adds to), its own times of 0 from the
        records', and a count of the rows (decoded in bulk) whose own time then disagrees
        with the record's (``wirekernel.finish_rows``). Returns the number of ``bad`` rows
        (the generic decoder's)."""
        top = int(cid.max(initial=0)) + 1

        def lut(codes: dict[int, int]) -> np.ndarray:
            table = np.zeros(max(top, max(codes, default=0) + 1), dtype=np.uint32)
            for c, code in codes.items():
                table[c] = code
            return table

        none_i = np.zeros(0, dtype=np.int64)
        lut_a = lut(a[0])
        lut_b = lut(b[0]) if b is not None else np.zeros(1, dtype=np.uint32)
        used_a = np.zeros(int(lut_a.max(initial=0)) + 1, dtype=bool)
        used_b = np.zeros(int(lut_b.max(initial=0)) + 1, dtype=bool)
        n_bad, n_off, i = wirekernel.finish_rows(
            cid, lut_a, a[1], lut_b, b[1] if b is not None else np.zeros(0, np.uint32), used_a,
            used_b, own, log_t, cast if cast is not None else none_i,
            pub_t if pub_t is not None else none_i, bad,
        )  # fmt: skip
        self.used[a[2]].update(np.flatnonzero(used_a).tolist())
        if b is not None:
            self.used[b[2]].update(np.flatnonzero(used_b).tolist())
        self.generic_rows += int(n_bad)
        if n_off:
            topic = self.s.channels[int(cid[i])].topic
            self.problem("arrival_log_time", int(n_off), f"{topic}: {what} at "
                         f"{int(own[i])} ns, log_time {int(log_t[i])}")  # fmt: skip
        return int(n_bad)

    def _votes(self, batch: Batch) -> None:
        off, cid = self._rows(batch, self.vote_ch)
        if not off.size:
            return
        t = self.vote_table
        at, _strings, bad, log_t, pub_t = self._bulk(batch, "vote", off, cid, t)
        rows = slice(at, at + off.size)
        value = t.col("value", rows).view(np.float64)
        prio = t.col("priority", rows).view(np.float64)
        life = t.col("lifetime_ns", rows).view(np.int64)
        seq = t.col("seq", rows).view(np.int64)
        arr = t.col("arrival_ns", rows).view(np.int64)
        cast = t.col("cast_ns", rows).view(np.int64)
        eff_names, beh_names = t.col("effector", rows), t.col("behavior", rows)
        en, bn = self.names["effector"], self.names["behavior"]
        n_bad = self._finish(
            "vote", cid, ({c: en.code(e) for c, (e, _) in self.vote_ch.items()}, eff_names,
                          "vote_effector"),
            ({c: bn.code(b) for c, (_, b) in self.vote_ch.items()}, beh_names, "vote_behavior"),
            arr, log_t, cast, pub_t, bad,
        )  # fmt: skip
        for i in np.flatnonzero(bad).tolist() if n_bad else ():
            c = int(cid[i])
            msg = self._generic(batch, c, int(off[i]))
            value[i], prio[i] = msg.value, msg.priority
            life[i], seq[i] = msg.lifetime_ns, msg.seq
            lt, pt = int(log_t[i]), int(pub_t[i])
            arr[i] = msg.arrival_ns or lt
            cast[i] = msg.cast_ns or pt
            if arr[i] != lt or cast[i] != pt:
                self.problem("arrival_log_time", 1, f"{self.s.channels[c].topic}: arrival_ns "
                             f"{arr[i]}, log_time {lt}")  # fmt: skip
            if msg.effector:
                eff_names[i] = en.code(msg.effector)
            if msg.behavior:
                beh_names[i] = bn.code(msg.behavior)
            if (msg.effector or self.vote_ch[c][0], msg.behavior or self.vote_ch[c][1]) != (
                self.vote_ch[c]
            ):
                self.problem("topic_name", 1, f"{self.s.channels[c].topic}: a vote of "
                             f"{msg.behavior!r} on {msg.effector!r}")  # fmt: skip
            self.used["vote_effector"].add(int(eff_names[i]))
            self.used["vote_behavior"].add(int(beh_names[i]))

    def _outputs(self, batch: Batch) -> None:
        off, cid = self._rows(batch, self.out_ch)
        if not off.size:
            return
        t = self.output_table
        at, strings, bad, log_t, _pub_t = self._bulk(batch, "output", off, cid, t)
        n = off.size
        rows = slice(at, at + n)
        value = t.col("value", rows).view(np.float64)
        mode = t.col("mode", rows).view(np.int64)
        n_live = t.col("n_live", rows).view(np.int64)
        clamped = t.col("clamped", rows)
        tt = t.col("t_ns", rows).view(np.int64)
        en = self.names["out_effector"]
        eff_names = t.col("effector", rows)
        n_bad = self._finish(
            "output", cid, ({c: en.code(e) for c, e in self.out_ch.items()}, eff_names,
                            "output_effector"), None, tt, log_t, None, None, bad,
        )  # fmt: skip
        wn = self.names["winner"]
        # a matched winner's number in winner_names, -1 for none: its code (last: None)
        wlut = np.array([wn.code(x) for x in self.winner_names] + [wn.code(None)], np.int64)
        winner = t.col("winner", rows)
        winner[:] = wlut[strings["winner"]]
        for i in np.flatnonzero(bad).tolist() if n_bad else ():
            c = int(cid[i])
            msg = self._generic(batch, c, int(off[i]))
            value[i], mode[i], n_live[i], clamped[i] = msg.value, msg.mode, msg.n_live, msg.clamped
            lt = int(log_t[i])
            tt[i] = msg.t_ns or lt
            if tt[i] != lt:
                self.problem("arrival_log_time", 1, f"{self.s.channels[c].topic}: t_ns {tt[i]}, "
                             f"log_time {lt}")  # fmt: skip
            if msg.effector and msg.effector != self.out_ch[c]:
                self.problem("topic_name", 1, f"{self.s.channels[c].topic}: an output of "
                             f"{msg.effector!r}")  # fmt: skip
            if msg.effector:
                eff_names[i] = en.code(msg.effector)
            self.used["output_effector"].add(int(eff_names[i]))
            winner[i] = wn.code(msg.winner or None)
        mn = self.names["mode"]
        # the channels of these rows (as np.unique(cid) finds them, without its sort)
        chans = sorted(c for c in self.out_ch if (o := batch.offsets.get(c)) is not None and o.size)
        if not (all(self.mode_names(c) == MODE_NAMES for c in chans) and not (
            (mode < 0).any() or (mode >= _MODE_COUNT).any()
        )):  # fmt: skip
            # by the names each channel's own schema declares (else the codes of the known
            # modes are their numbers)
            modes = np.empty(n, dtype=np.int64)
            for c in chans:
                sel = np.flatnonzero(cid == c)
                names = self.mode_names(c)
                nums, inverse = np.unique(mode[sel], return_inverse=True)
                codes = np.array([mn.code(names.get(k, f"MODE_{k}")) for k in nums.tolist()])
                modes[sel] = codes[inverse]
            mode[:] = modes

    # -- frames
    def _result(self) -> RunLog:
        s = self.s
        votes = _frame(self.vote_table, VOTE_SCHEMA, self.vote_names)
        if not _sorted2(votes, "arrival_ns", "seq"):
            votes = votes.sort(["arrival_ns", "seq"], maintain_order=True)
        outputs = _frame(self.output_table, OUTPUT_SCHEMA, self.output_names)
        if not _sorted2(outputs, "t_ns"):
            outputs = outputs.sort("t_ns", maintain_order=True)
        events_rows: dict[str, list[Any]] = {k: [] for k in EVENT_SCHEMA}
        readings: dict[str, pl.DataFrame] = {}
        world_messages: dict[str, _Decoded] = {}
        world_topics = set(self.world.read_topics)
        sensor_fields = {name: dict(c.fields) for name, c in self.config.sensors.items()}
        for cid, topic in self.other_ch.items():
            rows = self.others[cid]
            if topic not in world_topics:
                self.others[cid] = []  # its bytes go once its rows are built
            if not rows:
                continue
            dec = self.decoder(cid)
            if topic == EVENTS_TOPIC:
                for t, data in rows:
                    m = dec(data)
                    events_rows["t_ns"].append(m.t_ns or t)
                    events_rows["kind"].append(m.kind)
                    events_rows["component"].append(m.component)
                    events_rows["detail"].append(m.detail)
            elif topic in world_topics:
                world_messages.setdefault(topic, _Decoded()).parts.append((dec, rows))
            else:
                name = topic[len(SENSOR_PREFIX) :]
                readings[name] = _readings_frame(rows, dec, sensor_fields.get(name))
        events = pl.DataFrame(events_rows, schema=EVENT_SCHEMA).sort("t_ns", maintain_order=True)
        summary = s.metadata.get("bbs.summary", {})
        mission: dict[str, Any] | None = None
        if summary.get("mission"):
            try:
                mission = json.loads(summary["mission"]) or None
            except json.JSONDecodeError:
                mission = None
        geometry = world_geometry(s)
        copied = summary.get("recovered") == "true"  # a copy made by bbs recover
        recovered = s.truncated or copied
        note = recovery_note(s, self.messages) if s.truncated else ""
        if copied:
            note = "; ".join(x for x in (summary.get("recovery_note", "recovered"), note) if x)
        log = RunLog(
            config=self.config,
            votes=votes,
            outputs=outputs,
            events=events,
            readings=readings,
            geometry=geometry,
            world=self.world.tables_from_messages(world_messages),
            mission=mission,
            recovered=recovered,
            recovery_note=note,
            path=s.path,
        )
        log.damage = [d.note for d in s.damage]
        if copied:
            self.problem("recovered", 1, note)
        eff, beh = self.names["effector"].values, self.names["behavior"].values
        used = self.used
        names = ({str(eff[c]) for c in used["vote_effector"]},
                 {str(beh[c]) for c in used["vote_behavior"]},
                 {str(eff[c]) for c in used["output_effector"]})  # fmt: skip
        log.problems = merge(scan_problems(s), self.problems, check_log(log, names))
        return log


@dataclass
class _Plan:
    """The compiled decoder's tables for one message type (see ``wirekernel.decode_rows``)."""

    chan_k: np.ndarray
    spec: np.ndarray
    slot_of: np.ndarray
    tgt: np.ndarray
    cand: np.ndarray
    centry: np.ndarray
    cbytes: np.ndarray


class _Table:
    """A message type's columns, preallocated (from the summary's message counts when it has
    them) and written in place batch by batch: no per-batch parts joined at the end. The
    numeric columns are the rows of one block holding their values' bits (uint64, viewed
    as float64 or int64); name columns hold codes (uint32)."""

    def __init__(self, numeric: list[str], names: list[str], capacity: int) -> None:
        self.numeric = {k: i for i, k in enumerate(numeric)}
        try:  # a summary's counts are only a hint (unread pages cost nothing)
            # (fresh: in small pages, see mcapscan.fresh)
            self.block = fresh((len(numeric), capacity), np.uint64)
            self.codes = {k: fresh(capacity, np.uint32) for k in names}
        except (MemoryError, ValueError, OSError, OverflowError):  # a count no file holds: grow
            self.block = np.empty((len(numeric), 0), dtype=np.uint64)
            self.codes = {k: np.empty(0, dtype=np.uint32) for k in names}
        self.n = 0
        # Why: the columns' first touch (a page fault per 4 KB, 0.03-0.04 s for the
        # benchmark log's 64 MB) was in the compiled decode; a thread of its own touches
        # them (madvise or numpy's fill, which release the GIL) while numba starts (a cold
        # load()) or while the first batch is decompressed (the decode waits for it: about
        # 0.01 s less CPU in all, measured with numba started). Not a chunk worker's: there
        # it held up the first batch. At most _PREFAULT bytes: a summary's count is only a
        # hint.
        rows = min(capacity, _PREFAULT // max(1, 8 * len(numeric) + 4 * len(names)))
        whole = rows == capacity  # (then each array at once)
        parts = ([self.block, *self.codes.values()] if whole else
                 [row[:rows] for row in self.block] + [c[:rows] for c in self.codes.values()])
        self._touching: threading.Thread | None = None
        if rows:
            self._touching = threading.Thread(target=_touch, args=(parts,),
                                              name="bbs-touch", daemon=True)  # fmt: skip
            self._touching.start()

        #: the name columns' string rows, batch by batch (:meth:`names_ahead`)
        self.parts: dict[str, list[Future[pl.Series]]] = {}
        self.ahead = 0  # rows they cover

    def names_ahead(self, names: Mapping[str, _Names], schema: Mapping[str, Any], start: int
                    ) -> None:  # fmt: skip
        """Start building the strings of the name columns' rows ``start`` up to the last
        one (a batch's, final) on a thread of their own. Why: the gathers from codes to
        strings were 0.02 s of the benchmark log's load() at its end, when nothing else
        runs; polars' gather releases the GIL, so here they overlap the next batches. The
        codes of those rows are not written again; the names they point at are only added
        to."""
        if start != self.ahead or self.n == start:
            return
        rows = slice(start, self.n)
        for name, nm in names.items():
            lookup = pl.Series(name, nm.values, dtype=schema[name])
            self.parts.setdefault(name, []).append(
                wirekernel.side_thread("bbs-names").submit(_gather, lookup, self.col(name, rows))
            )
        self.ahead = self.n

    def _ready(self) -> None:
        if self._touching is not None:
            self._touching.join()
            self._touching = None

    def reserve(self, m: int) -> int:
        """Room for ``m`` more rows; the first one's index."""
        self._ready()
        need = self.n + m
        cap = self.block.shape[1]
        if need > cap:  # more than the summary said (or it said nothing): grow
            new = max(need, 2 * cap)
            block = np.empty((self.block.shape[0], new), dtype=np.uint64)
            block[:, : self.n] = self.block[:, : self.n]
            self.block = block
            for k, a in self.codes.items():
                b = np.empty(new, dtype=a.dtype)
                b[: self.n] = a[: self.n]
                self.codes[k] = b
        at, self.n = self.n, need
        return at

    def col(self, name: str, rows: slice) -> np.ndarray:
        self._ready()
        if name in self.codes:
            return self.codes[name][rows]
        return self.block[self.numeric[name], rows]


_PREFAULT = 1 << 28


def _touch(parts: list[np.ndarray]) -> None:
    """Fault in the pages of each array (written: they are the columns to be), in one
    ``madvise(MADV_POPULATE_WRITE)`` per array where the kernel has it (Linux 5.14: half
    the cost of a fault per page, measured), else by writing zeros."""
    for a in parts:
        m: Any = a.base
        while isinstance(m, np.ndarray):
            m = m.base
        try:
            if not (_MADV_POPULATE_WRITE and isinstance(m, mmap.mmap) and a.nbytes == len(m)):
                raise OSError("not a whole mapping")
            m.madvise(_MADV_POPULATE_WRITE, 0, len(m))
        except (OSError, ValueError, AttributeError):
            a.fill(0)


_MADV_POPULATE_WRITE = getattr(mmap, "MADV_POPULATE_WRITE", 23 if sys.platform == "linux" else 0)


# the compiled decoder's columns, in order: (field name, what the column holds); a name
# column's kernel output is the matched name's number (per batch), "" pads to 8 columns
_VOTE_SLOTS = [
    ("value", wirekernel.T_F64), ("priority", wirekernel.T_F64),
    ("lifetime_ns", wirekernel.T_I64), ("seq", wirekernel.T_I64),
    ("arrival_ns", wirekernel.T_I64), ("cast_ns", wirekernel.T_I64),
    ("effector", wirekernel.T_STR), ("behavior", wirekernel.T_STR),
]  # fmt: skip
_OUTPUT_SLOTS = [
    ("t_ns", wirekernel.T_I64), ("value", wirekernel.T_F64), ("mode", wirekernel.T_I64),
    ("n_live", wirekernel.T_I64), ("clamped", wirekernel.T_BOOL),
    ("effector", wirekernel.T_STR), ("winner", wirekernel.T_STR),
]  # fmt: skip
_KIND_CODES = {
    "f64": wirekernel.F64, "f32": wirekernel.F32, "varint": wirekernel.VARINT,
    "uvarint": wirekernel.UVARINT, "varint32": wirekernel.VARINT32,
    "zigzag": wirekernel.ZIGZAG, "uvarint32": wirekernel.UVARINT32,
    "zigzag32": wirekernel.ZIGZAG32, "u64": wirekernel.U64, "i64": wirekernel.I64,
    "u32": wirekernel.U32, "i32": wirekernel.I32, "bool": wirekernel.BOOL,
    "bytes": wirekernel.BYTES,
}  # fmt: skip


class _Fields:
    """A message of the generic decoder, read as the bulk pass reads it: a field the
    producer's schema leaves out reads as its default (proto3's: 0, "", False; the times
    then come from the record, as docs/log-format.md says), and an integer that does not
    fit the log's int64 columns (a uint64 of 2**63 or more) is a one-line error naming it."""

    __slots__ = ("_msg", "_path", "_topic")

    def __init__(self, msg: Any, path: Any, topic: str) -> None:
        self._msg, self._path, self._topic = msg, path, topic

    def __getattr__(self, name: str) -> Any:
        value = getattr(self._msg, name, _DEFAULTS.get(name, 0))
        if isinstance(value, int) and not isinstance(value, bool) and not (
            -(2**63) <= value < 2**63
        ):  # fmt: skip
            raise LogError(f"{self._path}: {self._topic}: {name} = {value} does not fit the "
                           "log's 64-bit signed integers")  # fmt: skip
        return value


_DEFAULTS: dict[str, Any] = {"value": 0.0, "priority": 0.0, "effector": "", "behavior": "",
                             "winner": "", "clamped": False}  # fmt: skip


class _Names:
    """Strings as integer codes into a list: string columns are built once, at the end."""

    def __init__(self) -> None:
        self.values: list[str | None] = []
        self._codes: dict[str | None, int] = {}

    def code(self, name: str | None) -> int:
        c = self._codes.get(name)
        if c is None:
            c = self._codes[name] = len(self.values)
            self.values.append(name)
        return c


def _gather(lookup: pl.Series, codes: np.ndarray) -> pl.Series:
    return lookup.gather(pl.Series(codes, dtype=pl.UInt32))


def _frame(
    table: _Table, schema: dict[str, Any], names: Mapping[str, _Names]
) -> pl.DataFrame:
    if not table.n:
        return pl.DataFrame(schema=schema)
    cols: dict[str, pl.Series] = {}
    for name, dtype in schema.items():
        arr = table.col(name, slice(0, table.n))
        if name in names and table.ahead == table.n and table.parts.get(name):
            parts = [f.result() for f in table.parts.pop(name)]
            cols[name] = (parts[0] if len(parts) == 1 else pl.concat(parts)).alias(name)
        elif name in names:
            lookup = pl.Series(name, names[name].values, dtype=dtype)
            cols[name] = lookup.gather(pl.Series(arr, dtype=pl.UInt32)).alias(name)
        elif dtype == pl.Float64:
            cols[name] = pl.Series(name, arr.view(np.float64))
        elif dtype == pl.Boolean:
            cols[name] = pl.Series(name, arr != 0)
        else:
            cols[name] = pl.Series(name, arr.view(np.int64))
        del arr
        table.codes.pop(name, None)  # a name column's codes are no longer needed
    return pl.DataFrame(cols)


def _sorted2(df: pl.DataFrame, a: str, b: str | None = None) -> bool:
    """Whether ``df`` is sorted by ``a`` (strictly by ``(a, b)`` with ``b``), checked in
    steps of 64k rows so that the check allocates no column-sized temporaries."""
    if df.height < 2:
        return True
    x = df[a].to_numpy()
    y = df[b].to_numpy() if b is not None else None
    step = 1 << 16
    for i in range(0, x.size - 1, step):
        j = min(i + step, x.size - 1)
        x0, x1 = x[i:j], x[i + 1 : j + 1]
        if y is None:
            if (x1 < x0).any():
                return False
        elif not ((x1 > x0) | ((x1 == x0) & (y[i + 1 : j + 1] > y[i:j]))).all():
            return False
    return True


_PL_TYPES: dict[str, Any] = {
    "double": pl.Float64,
    "int64": pl.Int64,
    "bool": pl.Boolean,
    "string": pl.Utf8,
    "repeated double": pl.List(pl.Float64),
    "repeated int64": pl.List(pl.Int64),
    "repeated string": pl.List(pl.Utf8),
}


class _Decoded(Sequence[tuple[int, Any]]):
    """``(log time, message)`` of a topic's records, decoded one at a time as they are read
    (the world codec reads them once, in order): not every decoded message of a long log at
    once (about 1 KB each, most of ``load()``'s peak on a boat log before)."""

    def __init__(self) -> None:
        self.parts: list[tuple[Callable[[bytes], Any], list[tuple[int, bytes]]]] = []

    def __len__(self) -> int:
        return sum(len(rows) for _, rows in self.parts)

    @overload
    def __getitem__(self, i: int) -> tuple[int, Any]: ...
    @overload
    def __getitem__(self, i: slice) -> list[tuple[int, Any]]: ...
    def __getitem__(self, i: int | slice) -> tuple[int, Any] | list[tuple[int, Any]]:
        if isinstance(i, slice):
            return list(self)[i]
        if i < 0:
            i += len(self)
        for dec, rows in self.parts:
            if 0 <= i < len(rows):
                t, data = rows[i]
                return t, dec(data)
            i -= len(rows)
        raise IndexError(i)

    def __iter__(self) -> Iterator[tuple[int, Any]]:
        for dec, rows in self.parts:
            for t, data in rows:
                yield t, dec(data)


def _readings_frame(
    rows: list[tuple[int, bytes]], dec: Callable[[bytes], Any], fields: Mapping[str, str] | None
) -> pl.DataFrame:
    """Columns ``t_ns`` then the fields in the sensor schema's order (declaration order),
    typed from the declared field types. Each message is decoded, read and let go (not a
    list of every decoded message)."""
    names = [f.name for f in dec(rows[0][1]).DESCRIPTOR.fields]
    data: dict[str, list[Any]] = {"t_ns": [t for t, _ in rows]}
    cols = [data.setdefault(n, []) for n in names]
    for _, d in rows:
        m = dec(d)
        for n, col in zip(names, cols, strict=True):
            col.append(_py(getattr(m, n)))
    if fields is None:
        return pl.DataFrame(data)
    types = {n: _PL_TYPES[fields[n]] for n in names if fields.get(n) in _PL_TYPES}
    out: dict[str, Any] = dict(data)
    for n in names:
        kind = fields.get(n)
        if kind in _FIXED_LISTS:
            fixed = _fixed_list(n, data[n], _FIXED_LISTS[kind])
            if fixed is not None:
                out[n] = fixed
                types.pop(n, None)
    return pl.DataFrame(out, schema_overrides={"t_ns": pl.Int64, **types})


_FIXED_LISTS: dict[str, Any] = {"repeated double": np.float64, "repeated int64": np.int64}


def _fixed_list(name: str, lists: list[list[Any]], dtype: Any) -> pl.Series | None:
    """A repeated field whose every value has the same length, as a list column built from
    one numpy block. Why: polars builds a list column from Python lists one inner Series at
    a time (about 10 µs a row: most of a boat log's load(), whose sonar ranges are such a
    field). The same values and type; None (the general path) for ragged or empty lists,
    or integers numpy cannot hold."""
    k = len(lists[0]) if lists else 0
    if k == 0 or any(len(v) != k for v in lists):
        return None
    try:
        block = np.array(lists, dtype=dtype)
    except (OverflowError, TypeError, ValueError):
        return None
    inner = pl.Float64 if dtype is np.float64 else pl.Int64
    return pl.Series(name, block.ravel()).reshape((len(lists), k)).cast(pl.List(inner))


def _py(v: Any) -> Any:
    if hasattr(v, "__len__") and not isinstance(v, str | bytes):
        return list(v)
    return v
