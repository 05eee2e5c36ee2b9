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
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.descriptor_pool import DescriptorPool
from mcap.opcode import Opcode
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

from . import wire
from .mcapio import (
    MESSAGE_CHANNEL_AT,
    MESSAGE_DATA_AT,
    MESSAGE_FIXED_BODY,
    MESSAGE_LENGTH_AT,
    MESSAGE_LOG_TIME_AT,
    MESSAGE_PUBLISH_TIME_AT,
    RECORD_HEADER_SIZE,
)
from .mcapscan import Batch, Scan, corrupt_as_log_error, iter_batches, message_at, scan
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


@dataclass
class _Hdr:
    """The record headers of one batch's messages of some channels, in file order."""

    off: np.ndarray
    cid: np.ndarray
    start: np.ndarray
    end: np.ndarray
    views: wire.Views

    def log(self, rows: np.ndarray | None = None) -> np.ndarray:
        """The records' log times, for ``rows`` (all with ``None``)."""
        off = self.off if rows is None else self.off[rows]
        return np.asarray(self.views.u64[off + MESSAGE_LOG_TIME_AT].view(np.int64))

    def pub(self, rows: np.ndarray | None = None) -> np.ndarray:
        off = self.off if rows is None else self.off[rows]
        return np.asarray(self.views.u64[off + MESSAGE_PUBLISH_TIME_AT].view(np.int64))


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
        self.votes: list[dict[str, Any]] = []
        self.outputs: list[dict[str, Any]] = []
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
        self.problems: list[Problem] = []
        self.used: dict[str, set[int]] = {"vote_effector": set(), "vote_behavior": set(),
                                          "output_effector": set()}  # name codes, for checks
        self._mode_names: dict[int, dict[int, str]] = {}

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
        count_all = s.truncated
        for batch in iter_batches(s, None if count_all else wanted):
            if count_all:
                self.messages += sum(len(o) for o in batch.offsets.values())
            self._votes(batch)
            self._outputs(batch)
            for cid in self.other_ch:
                offs = batch.offsets.get(cid)
                if offs is None:
                    continue
                raw = batch.raw
                for off in offs.tolist():
                    self.others[cid].append(message_at(raw, off))
        return self._result()

    def _headers(self, batch: Batch, chans: Mapping[int, Any]) -> _Hdr | None:
        offs, cids = [], []
        for c in chans:
            o = batch.offsets.get(c)
            if o is not None and o.size:
                offs.append(o)
                cids.append(np.full(o.size, c, dtype=np.int64))
        if not offs:
            return None
        off: np.ndarray = np.concatenate(offs)
        cid: np.ndarray = np.concatenate(cids)
        order = np.argsort(off, kind="stable")
        off, cid = off[order], cid[order]
        v = wire.Views.of(batch.buf)
        n = len(batch.raw) - 16
        opcode = v.u8[np.minimum(off, v.n - 1)]
        length = v.u64[np.minimum(off + MESSAGE_LENGTH_AT, v.n - 8)]
        chan = (v.u32[np.minimum(off + MESSAGE_CHANNEL_AT, v.n - 4)] & np.uint32(0xFFFF)).astype(
            np.int64
        )
        if (
            (opcode != Opcode.MESSAGE).any()
            or (length >= np.uint64(1 << 56)).any()
            or (chan != cid).any()
        ):
            raise LogError(f"{self.s.path}: corrupt MCAP: a message index points at no message")
        length = length.astype(np.int64)
        end = off + RECORD_HEADER_SIZE + length
        if (end > n).any() or (length < MESSAGE_FIXED_BODY).any():
            raise LogError(f"{self.s.path}: corrupt MCAP: a message index points at no message")
        return _Hdr(off=off, cid=cid, start=off + MESSAGE_DATA_AT, end=end, views=v)

    def _decode(
        self, batch: Batch, h: _Hdr, names: list[str]
    ) -> tuple[dict[str, wire.Column], np.ndarray, list[tuple[int, np.ndarray, dict[str, str]]]]:
        """Vectorized decode of all rows. Returns the columns, the ``bad`` mask (rows left
        for the generic decoder) and, per template match, ``(channel, rows, strings)``: the
        string fields those rows hold (absent ones are not listed)."""
        v: wire.Views = h.views
        n = h.off.size
        cols: dict[str, wire.Column] | None = None
        col_kinds: dict[str, tuple[int, int, str]] | None = None
        bad = np.ones(n, dtype=bool)
        consts: list[tuple[int, np.ndarray, dict[str, str]]] = []
        by_schema: dict[int, list[int]] = {}
        for c in np.unique(h.cid).tolist():
            by_schema.setdefault(self.s.channels[c].schema_id, []).append(c)
        for _sid, cids in by_schema.items():
            desc = self.descriptor(cids[0])
            kinds = wire.field_kinds(desc, names) if (desc is not None and self.bulk) else None
            if kinds is None:
                continue
            if cols is None:
                cols, col_kinds = wire.new_columns(n, kinds), kinds
            elif {k: x[2] for k, x in kinds.items()} != {
                k: x[2] for k, x in (col_kinds or {}).items()
            }:
                continue  # a second, differently typed schema: generic decoder
            for c in cids:
                rows = np.flatnonzero(h.cid == c)
                todo = np.ones(rows.size, dtype=bool)
                sizes = h.end[rows] - h.start[rows]
                tried: set[int] = set()
                for _ in range(8):  # a few layouts per channel (e.g. with/without a winner)
                    left = np.flatnonzero(todo & ~np.isin(sizes, list(tried)))
                    if left.size == 0:
                        break
                    first = int(rows[left[0]])
                    data = bytes(batch.raw[h.start[first] : h.end[first]])
                    tried.add(len(data))
                    template = wire.template_of(data)
                    if template is None:
                        continue
                    same = np.flatnonzero(todo & (sizes == len(data)))
                    ok, strings = wire.decode_template(
                        v, h.start[rows[same]], kinds, template, data, cols, rows[same]
                    )
                    sel = rows[same[ok]]
                    bad[sel] = False
                    todo[same[ok]] = False
                    try:
                        text = {k: b.decode() for k, b in strings.items()}
                    except UnicodeDecodeError:
                        bad[sel] = True
                        continue
                    consts.append((c, sel, text))
                rest = rows[todo]
                if rest.size:
                    part, pbad = wire.decode_flat(v, h.start[rest], h.end[rest], kinds)
                    self._merge(cols, part, names, n, rest, None)
                    bad[rest] = pbad
        if cols is None:
            cols = {}
        for name in names:
            if name not in cols:
                cols[name] = _empty_column(n, None)
        return cols, bad, consts

    @staticmethod
    def _merge(
        cols: dict[str, wire.Column],
        part: dict[str, wire.Column],
        names: list[str],
        n: int,
        rows: np.ndarray,
        pick: np.ndarray | None,
    ) -> None:
        """Copy ``part`` (optionally only its rows ``pick``) into ``cols`` at ``rows``."""
        for name in names:
            got = part.get(name)
            col = cols.get(name)
            if col is None:
                col = cols[name] = _empty_column(n, got)
            if got is None:
                continue
            vals = got.values if pick is None else got.values[pick]
            if col.values.dtype != vals.dtype:
                col.values = col.values.astype(np.float64)
            col.values[rows] = vals
            col.present[rows] = got.present if pick is None else got.present[pick]
            if got.length is not None:
                if col.length is None:
                    col.length = np.zeros(n, dtype=np.int64)
                col.length[rows] = got.length if pick is None else got.length[pick]

    def _name_ok(
        self, v: wire.Views, col: wire.Column, cid: np.ndarray, expected: Mapping[int, str]
    ) -> np.ndarray:
        """Rows whose string field is absent/empty or equals the topic's name."""
        assert col.length is not None
        ok = ~col.present | (col.length == 0)
        for c, name in expected.items():
            rows = np.flatnonzero((cid == c) & ~ok)
            if rows.size:
                eq = wire.bytes_equal(v, col.values[rows], col.length[rows], name.encode())
                ok[rows[eq]] = True
        return np.asarray(ok)

    def _times(
        self, what: str, own: np.ndarray, log_t: np.ndarray, cast: np.ndarray | None,
        pub_t: np.ndarray | None, bad: np.ndarray, cid: np.ndarray,
    ) -> None:
        """Count the rows (decoded in bulk) whose own time disagrees with the record's."""
        off = (own != log_t) & ~bad
        if cast is not None and pub_t is not None:
            off |= (cast != pub_t) & ~bad
        if off.any():
            i = int(np.argmax(off))
            topic = self.s.channels[int(cid[i])].topic
            self.problem("arrival_log_time", int(off.sum()), f"{topic}: {what} at "
                         f"{int(own[i])} ns, log_time {int(log_t[i])}")  # fmt: skip

    def _votes(self, batch: Batch) -> None:
        h = self._headers(batch, self.vote_ch)
        if h is None:
            return
        v, cid = h.views, h.cid
        cols, bad, consts = self._decode(batch, h, _VOTE_FIELDS)
        en, bn = self.names["effector"], self.names["behavior"]
        lut_e = {c: en.code(e) for c, (e, _) in self.vote_ch.items()}
        lut_b = {c: bn.code(b) for c, (_, b) in self.vote_ch.items()}
        eff_names = _lut(cid, lut_e)
        beh_names = _lut(cid, lut_b)
        known = np.zeros(cid.size, dtype=bool)
        for c, rows, text in consts:
            e, b = (
                text.get("effector") or self.vote_ch[c][0],
                text.get("behavior") or self.vote_ch[c][1],
            )
            if (e, b) != self.vote_ch[c]:
                self.problem("topic_name", rows.size, f"{self.s.channels[c].topic}: a vote of "
                             f"{b!r} on {e!r}")  # fmt: skip
            eff_names[rows] = en.code(e)
            beh_names[rows] = bn.code(b)
            known[rows] = True
        rest = ~known & ~bad
        vote_e = {c: e for c, (e, _) in self.vote_ch.items()}
        vote_b = {c: b for c, (_, b) in self.vote_ch.items()}
        bad |= rest & ~self._name_ok(v, cols["behavior"], cid, vote_b)
        bad |= rest & ~self._name_ok(v, cols["effector"], cid, vote_e)
        value = cols["value"].values.astype(np.float64)
        prio = cols["priority"].values.astype(np.float64)
        life = cols["lifetime_ns"].values.astype(np.int64)
        seq = cols["seq"].values.astype(np.int64)
        arr = cols["arrival_ns"].values.astype(np.int64)
        cast = cols["cast_ns"].values.astype(np.int64)
        log_t, pub_t = h.log(), h.pub()
        zero = arr == 0
        arr[zero] = log_t[zero]
        zero = cast == 0
        cast[zero] = pub_t[zero]
        self._times("vote", arr, log_t, cast, pub_t, bad, cid)
        self.generic_rows += int(bad.sum())
        for i in np.flatnonzero(bad).tolist():
            c = int(cid[i])
            msg = self.decoder(c)(bytes(batch.raw[h.start[i] : h.end[i]]))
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
        self.used["vote_effector"] |= _used(eff_names)
        self.used["vote_behavior"] |= _used(beh_names)
        self.votes.append({
            "effector": eff_names, "behavior": beh_names, "arrival_ns": arr, "cast_ns": cast,
            "value": value, "priority": prio, "lifetime_ns": life, "seq": seq,
        })  # fmt: skip

    def _outputs(self, batch: Batch) -> None:
        h = self._headers(batch, self.out_ch)
        if h is None:
            return
        v, cid = h.views, h.cid
        cols, bad, consts = self._decode(batch, h, _OUTPUT_FIELDS)
        known = np.zeros(cid.size, dtype=bool)
        for _c, rows, _text in consts:
            known[rows] = True
        bad |= ~known & ~bad & ~self._name_ok(v, cols["effector"], cid, self.out_ch)
        n = cid.size
        value = cols["value"].values.astype(np.float64)
        mode = cols["mode"].values.astype(np.int64)
        n_live = cols["n_live"].values.astype(np.int64)
        clamped = cols["clamped"].values.astype(bool)
        t = cols["t_ns"].values.astype(np.int64)
        zero = np.flatnonzero(t == 0)
        log_t = h.log()
        t[zero] = log_t[zero]
        self._times("output", t, log_t, None, None, bad, cid)
        en = self.names["out_effector"]
        eff_names = _lut(cid, {c: en.code(e) for c, e in self.out_ch.items()})
        wn = self.names["winner"]
        winner = np.full(n, wn.code(None), dtype=np.int64)
        for _c, crow, text in consts:
            if text.get("effector"):
                eff_names[crow] = en.code(text["effector"])
            winner[crow] = wn.code(text.get("winner") or None)
        wc = cols["winner"]
        assert wc.length is not None
        has = wc.present & (wc.length > 0)
        rows = np.flatnonzero(has & ~bad & ~known)
        matched = np.zeros(rows.size, dtype=bool)
        for name in self.winner_names:
            eq = wire.bytes_equal(v, wc.values[rows], wc.length[rows], name.encode()) & ~matched
            winner[rows[eq]] = wn.code(name)
            matched |= eq
        bad[rows[~matched]] = True
        self.generic_rows += int(bad.sum())
        for i in np.flatnonzero(bad).tolist():
            c = int(cid[i])
            msg = self.decoder(c)(bytes(batch.raw[h.start[i] : h.end[i]]))
            value[i], mode[i], n_live[i], clamped[i] = msg.value, msg.mode, msg.n_live, msg.clamped
            lt = int(log_t[i])
            t[i] = msg.t_ns or lt
            if t[i] != lt:
                self.problem("arrival_log_time", 1, f"{self.s.channels[c].topic}: t_ns {t[i]}, "
                             f"log_time {lt}")  # fmt: skip
            if msg.effector and msg.effector != self.out_ch[c]:
                self.problem("topic_name", 1, f"{self.s.channels[c].topic}: an output of "
                             f"{msg.effector!r}")  # fmt: skip
            if msg.effector:
                eff_names[i] = en.code(msg.effector)
            winner[i] = wn.code(msg.winner or None)
        mn = self.names["mode"]
        chans = np.unique(cid).tolist()
        if all(self.mode_names(c) == MODE_NAMES for c in chans) and not (
            (mode < 0).any() or (mode >= _MODE_COUNT).any()
        ):
            modes = mode  # the codes of the known modes are their numbers
        else:  # by the names each channel's own schema declares
            modes = np.empty(n, dtype=np.int64)
            for c in chans:
                rows = np.flatnonzero(cid == c)
                names = self.mode_names(c)
                nums, inverse = np.unique(mode[rows], return_inverse=True)
                codes = np.array([mn.code(names.get(k, f"MODE_{k}")) for k in nums.tolist()])
                modes[rows] = codes[inverse]
        self.used["output_effector"] |= _used(eff_names)
        self.outputs.append({
            "effector": eff_names, "t_ns": t, "value": value, "mode": modes,
            "n_live": n_live, "winner": winner, "clamped": clamped,
        })  # fmt: skip

    # -- frames
    def _result(self) -> RunLog:
        s = self.s
        nm = self.names
        votes = _frame(
            self.votes, VOTE_SCHEMA, {"effector": nm["effector"], "behavior": nm["behavior"]}
        )
        if not _sorted2(votes, "arrival_ns", "seq"):
            votes = votes.sort(["arrival_ns", "seq"], maintain_order=True)
        outputs = _frame(
            self.outputs,
            OUTPUT_SCHEMA,
            {"effector": nm["out_effector"], "winner": nm["winner"], "mode": nm["mode"]},
        )
        if outputs.height and not bool((np.diff(outputs["t_ns"].to_numpy()) >= 0).all()):
            outputs = outputs.sort("t_ns", maintain_order=True)
        events_rows: dict[str, list[Any]] = {k: [] for k in EVENT_SCHEMA}
        readings: dict[str, pl.DataFrame] = {}
        world_messages: dict[str, list[tuple[int, Any]]] = {}
        world_topics = set(self.world.read_topics)
        sensor_fields = {name: dict(c.fields) for name, c in self.config.sensors.items()}
        for cid, topic in self.other_ch.items():
            rows = self.others[cid]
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
                world_messages.setdefault(topic, []).extend((t, dec(d)) for t, d in rows)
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


def _empty_column(n: int, like: wire.Column | None) -> wire.Column:
    dtype = like.values.dtype if like is not None else np.float64
    return wire.Column(
        np.zeros(n, dtype=dtype),
        np.zeros(n, dtype=bool),
        np.zeros(n, dtype=np.int64) if like is None or like.length is not None else None,
    )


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


def _used(codes: np.ndarray) -> set[int]:
    """The distinct codes in ``codes`` (small non-negative ints), without a sort."""
    return set(np.flatnonzero(np.bincount(codes)).tolist()) if codes.size else set()


def _lut(cid: np.ndarray, codes: Mapping[int, int]) -> np.ndarray:
    """Per-row codes from per-channel codes."""
    top = int(cid.max()) + 1 if cid.size else 1
    table = np.zeros(top, dtype=np.int64)
    for c, code in codes.items():
        if c < top:
            table[c] = code
    return np.asarray(table[cid])


def _frame(
    parts: list[dict[str, Any]], schema: dict[str, Any], names: Mapping[str, _Names]
) -> pl.DataFrame:
    if not parts:
        return pl.DataFrame(schema=schema)
    cols: dict[str, pl.Series] = {}
    for name, dtype in schema.items():
        arrays = [p[name] for p in parts]
        arr = np.concatenate(arrays) if len(arrays) > 1 else arrays[0]
        if name in names:
            lookup = pl.Series(name, names[name].values, dtype=dtype)
            cols[name] = lookup.gather(pl.Series(arr, dtype=pl.UInt32)).alias(name)
        else:
            cols[name] = pl.Series(name, arr, dtype=dtype)
    return pl.DataFrame(cols)


def _sorted2(df: pl.DataFrame, a: str, b: str) -> bool:
    if df.height < 2:
        return True
    x, y = df[a].to_numpy(), df[b].to_numpy()
    dx = np.diff(x)
    return bool(((dx > 0) | ((dx == 0) & (np.diff(y) > 0))).all())


_PL_TYPES: dict[str, Any] = {
    "double": pl.Float64,
    "int64": pl.Int64,
    "bool": pl.Boolean,
    "string": pl.Utf8,
    "repeated double": pl.List(pl.Float64),
    "repeated int64": pl.List(pl.Int64),
    "repeated string": pl.List(pl.Utf8),
}


def _readings_frame(
    rows: list[tuple[int, bytes]], dec: Callable[[bytes], Any], fields: Mapping[str, str] | None
) -> pl.DataFrame:
    """Columns ``t_ns`` then the fields in the sensor schema's order (declaration order),
    typed from the declared field types."""
    msgs = [dec(d) for _, d in rows]
    names = [f.name for f in msgs[0].DESCRIPTOR.fields]
    data: dict[str, list[Any]] = {"t_ns": [t for t, _ in rows]}
    for n in names:
        data[n] = [_py(getattr(m, n)) for m in msgs]
    if fields is None:
        return pl.DataFrame(data)
    types = {n: _PL_TYPES[fields[n]] for n in names if fields.get(n) in _PL_TYPES}
    return pl.DataFrame(data, schema_overrides={"t_ns": pl.Int64, **types})


def _py(v: Any) -> Any:
    if hasattr(v, "__len__") and not isinstance(v, str | bytes):
        return list(v)
    return v
