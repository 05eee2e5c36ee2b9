"""Logs made from logs: ``bbs filter`` (a selection of one log) and ``bbs merge`` (pieces of
one run joined), both written through :class:`~recorders.recorder.McapRecorder`, so that
they are bbs logs like any other; and the metadata records of a log as written
(``bbs info --metadata``). See docs/log-format.md, "Filtered and merged logs".
"""

from __future__ import annotations

import dataclasses
import heapq
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, cast

import polars as pl

from bbs_replay.errors import LogError
from bbs_replay.logcut import CARRY_RULE, Selection, cut, world_snapshots
from bbs_replay.records import EffectorOutput, Event, Mode, Reading
from bbs_replay.runlog import RunConfig, RunLog, strict_json
from bbs_replay.sinks import RunInfo, RunSummary
from bbs_replay.vote import Vote

from .mcapscan import scan
from .reader import load
from .recorder import McapRecorder

FILTER_RECORD = "bbs.filter"
MERGE_RECORD = "bbs.merge"


def metadata_records(path: str | Path) -> dict[str, dict[str, str]]:
    """Every metadata record of an MCAP file, by name, as written (string values)."""
    s = scan(path)
    try:
        return {name: dict(values) for name, values in s.metadata.items()}
    finally:
        s.close()


def run_info(config: RunConfig) -> RunInfo:
    """The run information a recorder starts from, back from a log's ``bbs.run``."""
    return RunInfo(
        package_version=config.package_version, policy=config.policy, p_max=config.p_max,
        supersede=config.supersede, seed=config.seed, duration_ns=config.duration_ns,
        agent=config.agent, scenario=config.scenario, clock=config.clock,
        start_ns=config.start_ns,
    )  # fmt: skip


_MODES = {m.name: m for m in Mode}
#: (time, stream, record): streams 0 votes, 1 outputs, 2 events, 3 world, 4 readings
Item = tuple[int, int, Any]


def _items(log: RunLog) -> Iterator[Item]:
    """Every record of ``log`` in time order (at equal times in stream order)."""

    def votes() -> Iterator[Item]:
        cols = ("behavior", "effector", "value", "priority", "lifetime_ns", "cast_ns",
                "arrival_ns", "seq")  # fmt: skip
        for row in log.votes.select(cols).iter_rows():
            v = Vote(*row)
            yield v.arrival_ns, 0, v

    def outputs() -> Iterator[Item]:
        for e, t, x, mode, n, w, c in log.outputs.iter_rows():
            # a foreign log's MODE_UNSPECIFIED (0) stays 0
            yield t, 1, EffectorOutput(e, t, x, _MODES.get(mode, cast(Mode, 0)), n, w, c)

    def events() -> Iterator[Item]:
        for t, k, c, d in log.events.iter_rows():
            yield t, 2, Event(t, k, c, d)

    def world() -> Iterator[Item]:
        for t, snap in world_snapshots(log):
            yield t, 3, snap

    def readings(sensor: str, df: pl.DataFrame) -> Iterator[Item]:
        for row in df.sort("t_ns", maintain_order=True).iter_rows(named=True):
            t = row.pop("t_ns")
            yield t, 4, Reading(sensor, t, row)

    streams = [votes(), outputs(), events(), world()]
    streams += [readings(s, df) for s, df in sorted(log.readings.items()) if df.height]
    yield from heapq.merge(*streams, key=lambda it: (it[0], it[1]))


def write_log(
    log: RunLog,
    dest: str | Path | IO[bytes],
    *,
    summary: RunSummary,
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    compression: str = "zstd",
) -> dict[str, int]:
    """Write ``log`` as a bbs log through the recorder, in time order; ``summary`` gives
    ``bbs.summary`` (its counts are replaced by what was written). Returns the counts."""
    rec = McapRecorder(dest, compression=compression, geometry=log.geometry, metadata=metadata)
    rec.start(run_info(log.config))
    try:
        for t, stream, item in _items(log):
            if stream == 0:
                rec.vote(item)
            elif stream == 1:
                rec.output(item)
            elif stream == 2:
                rec.event(item)
            elif stream == 3:
                rec.world(t, item)
            else:
                rec.reading(item)
    except BaseException:
        rec.finish(dataclasses.replace(summary, interrupted=True))
        raise
    c = rec.counts
    rec.finish(dataclasses.replace(summary, readings=c["readings"], votes=c["votes"],
                                   outputs=c["outputs"], events=c["events"]))  # fmt: skip
    return dict(c)


def _per_component(events: pl.DataFrame, kind: str) -> dict[str, int]:
    return dict(Counter(events.filter(pl.col("kind") == kind)["component"].to_list()))


def _summary_of(log: RunLog, md: Mapping[str, str] | None, end_ns: int) -> RunSummary:
    return RunSummary(
        end_ns=end_ns,
        refused=_per_component(log.events, "refused_vote"),
        faults=_per_component(log.events, "fault"),
        interrupted=(md or {}).get("interrupted") == "true",
        mission=dict(log.mission or {}),
    )


def _end_ns(log: RunLog, md: Mapping[str, str] | None) -> int:
    try:
        return int((md or {})["end_ns"])
    except (KeyError, ValueError):
        return log.end_ns


@dataclass
class Written:
    """What ``filter_log`` or ``merge_logs`` wrote: counts, votes carried in, and the
    metadata record that says what the log is."""

    counts: dict[str, int]
    carried: int
    record: dict[str, str]


def filter_log(
    src: str | Path,
    dest: str | Path | IO[bytes],
    sel: Selection,
    *,
    compression: str = "zstd",
    log: RunLog | None = None,
) -> Written:
    """Write what ``sel`` keeps of the log ``src`` (already ``log``, if given) to ``dest``,
    with a ``bbs.filter`` record saying what was kept (docs/log-format.md). Times are the
    source's."""
    log = load(src) if log is None else log
    md = metadata_records(src)
    c = cut(log, sel)
    end = _end_ns(log, md.get("bbs.summary"))
    if sel.end_ns is not None:
        end = min(end, sel.end_ns)
    record = {
        "source": str(src),
        "start_ns": "" if sel.start_ns is None else str(sel.start_ns),
        "end_ns": "" if sel.end_ns is None else str(sel.end_ns),
        "behaviors": strict_json(c.log.config.behavior_names()),
        "effectors": strict_json(c.log.config.effector_names()),
        "topics": strict_json(list(sel.topics)),
        "dropped": strict_json(c.dropped),
        "world": "true" if c.world else "false",
        "carried_votes": str(c.carried),
        "carry_rule": CARRY_RULE,
        "source_recovered": "true" if log.recovered else "false",
        "previous": strict_json(md[FILTER_RECORD]) if FILTER_RECORD in md else "",
    }
    counts = write_log(c.log, dest, summary=_summary_of(c.log, md.get("bbs.summary"), end),
                       metadata={FILTER_RECORD: record}, compression=compression)  # fmt: skip
    return Written(counts, c.carried, record)


# --------------------------------------------------------------------------- merge

#: the bbs.run fields that say which run a log is of (two logs agreeing on them are pieces
#: of one run; the agent is compared component by component)
RUN_FIELDS = ("format_version", "policy", "p_max", "supersede", "seed", "scenario", "clock",
              "start_ns", "duration_ns")  # fmt: skip


def _union_agent(logs: Sequence[tuple[str, RunLog]]) -> dict[str, Any]:
    """The components of every piece, by name, in the order of the piece with most; the
    same name with another description means another run."""
    first_path, first = max(logs, key=lambda pl_: len(pl_[1].config.agent.get("components", [])))
    agent = dict(first.config.agent)
    comps = list(agent.get("components", []))
    by_name = {c.get("name"): (first_path, c) for c in comps}
    for path, log in logs:
        for c in log.config.agent.get("components", []):
            seen = by_name.get(c.get("name"))
            if seen is None:
                by_name[c.get("name")] = (path, c)
                comps.append(c)
            elif seen[1] != c:
                raise LogError(f"{seen[0]} and {path} are not pieces of one run: component "
                               f"{c.get('name')!r} differs")  # fmt: skip
    agent["components"] = comps
    return agent


def _concat(frames: Sequence[pl.DataFrame | None], by: list[str]) -> pl.DataFrame | None:
    got = [f for f in frames if f is not None and f.height]
    if not got:
        return next((f for f in frames if f is not None), None)
    return pl.concat(got, how="vertical_relaxed").unique(maintain_order=True).sort(
        by, maintain_order=True)  # fmt: skip


def merge_logs(
    srcs: Sequence[str | Path], dest: str | Path | IO[bytes], *, compression: str = "zstd"
) -> Written:
    """Join pieces of **one run** (``bbs filter`` windows or selections of it, in any order,
    overlapping or not) into one log: the union of their records, each record once.
    Logs of different runs are refused: a bbs log is one run (one agent, one sequence of
    votes), and mixing the votes of two runs into one fusion means nothing."""
    if len(srcs) < 2:
        raise LogError("bbs merge needs at least two logs")
    logs = [(str(p), load(p)) for p in srcs]
    mds = [metadata_records(p) for p in srcs]
    p0, l0 = logs[0]
    m0 = l0.config.to_metadata()
    for path, log in logs[1:]:
        m = log.config.to_metadata()
        for k in RUN_FIELDS:
            if m[k] != m0[k]:
                a, b = m0[k].splitlines()[:1] or [""], m[k].splitlines()[:1] or [""]
                raise LogError(
                    f"{p0} and {path} are different runs ({k}: {a[0][:40]!r} vs "
                    f"{b[0][:40]!r}); a bbs log holds one run, so only pieces of one run "
                    "merge (compare runs with bbs replay or bbs report on each)"
                )
    agent = _union_agent(logs)
    config = dataclasses.replace(l0.config, agent=agent, specs=())
    readings: dict[str, pl.DataFrame] = {}
    for s in sorted({s for _, lg in logs for s in lg.readings}):
        df = _concat([lg.readings.get(s) for _, lg in logs], ["t_ns"])
        if df is not None:
            readings[s] = df
    votes = _concat([lg.votes for _, lg in logs], ["arrival_ns", "seq"])
    outputs = _concat([lg.outputs for _, lg in logs], ["t_ns"])
    events = _concat([lg.events for _, lg in logs], ["t_ns"])
    assert votes is not None and outputs is not None and events is not None
    merged = RunLog(
        config=config, votes=votes, outputs=outputs, events=events, readings=readings,
        geometry=next((lg.geometry for _, lg in logs if lg.geometry is not None), None),
        boat=_concat([lg.boat for _, lg in logs], ["t_ns"]),
        mission=next((lg.mission for _, lg in logs if lg.mission), None),
        movers=_concat([lg.movers for _, lg in logs], ["t_ns"]),
    )  # fmt: skip
    summaries = [md.get("bbs.summary") for md in mds]
    end = max(_end_ns(lg, sm) for (_, lg), sm in zip(logs, summaries, strict=True))
    summary = _summary_of(merged, None, end)
    summary.interrupted = any((sm or {}).get("interrupted") == "true" for sm in summaries)
    record = {
        "sources": strict_json([p for p, _ in logs]),
        "filters": strict_json([md.get(FILTER_RECORD, {}) for md in mds]),
        "recovered": strict_json([lg.recovered for _, lg in logs]),
    }
    counts = write_log(merged, dest, summary=summary, metadata={MERGE_RECORD: record},
                       compression=compression)  # fmt: skip
    return Written(counts, 0, record)
