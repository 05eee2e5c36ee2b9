"""What any MCAP file holds: topics, schemas, counts, rates, duration (``bbs info``).

:func:`summarize` works on every MCAP file, bbs log or not, whole or truncated; for a bbs log
:func:`summarize_run` adds the run: policy, components and their rates, mission metrics.
The keys are documented in docs/json-outputs.md (``## bbs info``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from bbs_replay.errors import LogError
from bbs_replay.logcheck import counts
from bbs_replay.runlog import BehaviorSpec, EffectorSpec, RunConfig, SensorSpec
from bbs_replay.worlds import DEFAULT_WORLD, get_world, world_of

from .mcapscan import Scan, corrupt_as_log_error, iter_batches, iter_log_times, message_at, scan
from .reader import config_of, recovery_note, world_geometry

#: the mission keys ``bbs info`` always shows for a log of the default world (or of none)
MISSION_KEYS = tuple(get_world(DEFAULT_WORLD).mission_keys)


def _rate(n: int, first: int | None, last: int | None) -> float | None:
    if n < 2 or first is None or last is None or last <= first:
        return None
    return (n - 1) / ((last - first) / 1e9)


def summarize(path: str | Path) -> dict[str, Any]:
    """A generic summary of one MCAP file (raises :class:`LogError` if it is not one)."""
    s = scan(path)
    try:
        with corrupt_as_log_error(path):
            return _summarize(s)
    finally:
        s.close()


def _summarize(s: Scan) -> dict[str, Any]:
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    for cid, times in iter_log_times(s):
        if times.size == 0:
            continue
        counts[cid] = counts.get(cid, 0) + int(times.size)
        lo, hi = int(times.min()), int(times.max())
        first[cid] = min(first.get(cid, lo), lo)
        last[cid] = max(last.get(cid, hi), hi)
    total = sum(counts.values())
    start = min(first.values()) if first else None
    end = max(last.values()) if last else None
    topics = []
    for cid, ch in sorted(s.channels.items(), key=lambda kv: kv[1].topic):
        schema = s.schemas.get(ch.schema_id)
        n = counts.get(cid, 0)
        topics.append({
            "topic": ch.topic,
            "schema": schema.name if schema is not None else "",
            "encoding": ch.message_encoding,
            "messages": n,
            "first_ns": first.get(cid),
            "last_ns": last.get(cid),
            "rate_hz": _rate(n, first.get(cid), last.get(cid)),
        })  # fmt: skip
    compressions = sorted({c.compression or "none" for c in s.chunks})
    copied = s.metadata.get("bbs.summary", {}).get("recovered") == "true"  # by bbs recover
    notes = (s.metadata.get("bbs.summary", {}).get("recovery_note", "") if copied else "",
             recovery_note(s, total) if s.truncated else "")  # fmt: skip
    return {
        "path": s.path,
        "kind": "bbs" if "bbs.run" in s.metadata else "mcap",
        "whole": not s.truncated and not s.damage,
        "recovered": s.truncated or copied,
        "recovery_note": "; ".join(x for x in notes if x),
        "damage": [d.note for d in s.damage],
        "messages": total,
        "chunks": len(s.chunks),
        "compression": compressions,
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) / 1e9 if start is not None and end is not None else 0.0,
        "topics": topics,
        "schemas": sorted({sc.name for sc in s.schemas.values()}),
        "metadata": sorted(s.metadata),
        "bytes": s.size,
    }


def summarize_run(path: str | Path) -> dict[str, Any]:
    """The generic summary plus, for a bbs log, the run (LogError if the file is not MCAP;
    a non-bbs MCAP gets the generic summary only, ``kind == "mcap"``)."""
    s = scan(path)
    try:
        with corrupt_as_log_error(path):
            info = _summarize(s)
            if info["kind"] != "bbs":
                return info
            config = config_of(s)
            info.update(_run_part(s, config, info))
            info.update(_checks(s))
            return info
    finally:
        s.close()


def _run_part(s: Scan, config: RunConfig, info: dict[str, Any]) -> dict[str, Any]:
    by_topic = {t["topic"]: t for t in info["topics"]}
    summary_md = s.metadata.get("bbs.summary")
    summary: dict[str, Any] | None = None
    recorded: dict[str, Any] | None = None
    if summary_md is not None:
        summary = {}
        for k in ("end_ns", "readings", "votes", "outputs", "events"):
            try:
                summary[k] = int(summary_md.get(k, ""))
            except ValueError:
                summary[k] = None
        summary["interrupted"] = summary_md.get("interrupted") == "true"
        for k in ("refused", "faults", "deadline_misses", "dropped"):
            try:
                summary[k] = json.loads(summary_md.get(k, "{}"))
            except json.JSONDecodeError:
                summary[k] = {}
        try:
            recorded = dict(json.loads(summary_md.get("mission", "{}")) or {})
        except (json.JSONDecodeError, TypeError, ValueError):
            recorded = {}
    world = world_of(by_topic)
    mission_out = world.mission(recorded, lambda topic: _last_message(s, topic), world_geometry(s))
    start = config.start_ns
    end = summary["end_ns"] if summary and summary.get("end_ns") is not None else info["end_ns"]
    run_s = (end - start) / 1e9 if end is not None else 0.0
    components = []
    for c in config.specs:
        name, period = c.name, c.period_ns
        kind = {SensorSpec: "sensor", BehaviorSpec: "behavior", EffectorSpec: "effector"}[type(c)]
        if kind == "sensor":
            topics = [f"/bbs/sensors/{name}"]
        elif kind == "effector":
            topics = [f"/bbs/effectors/{name}"]
        else:
            topics = [t for t in by_topic if t.startswith("/bbs/votes/") and
                      t.rsplit("/", 1)[1] == name]  # fmt: skip
        n = sum(by_topic[t]["messages"] for t in topics if t in by_topic)
        components.append({
            "name": name,
            "kind": kind,
            "period_ns": period,
            "rate_hz": 1e9 / period if period else None,
            "messages": n,
            "measured_rate_hz": n / run_s if run_s > 0 else None,  # over the run, as documented
            **_details(c),
        })  # fmt: skip

    def count(prefix: str) -> int:
        return sum(t["messages"] for t in info["topics"] if t["topic"].startswith(prefix))

    return {
        "format_version": config.format_version,
        "package_version": config.package_version,
        "policy": config.policy,
        "p_max": config.p_max,
        "supersede": config.supersede,
        "seed": config.seed,
        "clock": config.clock,
        "run_start_ns": start,
        "run_end_ns": end,
        "run_duration_s": run_s,
        "planned_duration_s": config.duration_ns / 1e9,
        "scenario": config.scenario.splitlines()[0] if config.scenario else "",
        "counts": {
            "votes": count("/bbs/votes/"),
            "outputs": count("/bbs/effectors/"),
            "readings": count("/bbs/sensors/"),
            "events": count("/bbs/events"),
            "world": count("/world/"),
        },
        "summary": summary,
        "interrupted": summary["interrupted"] if summary else None,
        "components": components,
        "mission": mission_out,
    }


def _checks(s: Scan) -> dict[str, Any]:
    """What ``bbs doctor`` finds, counted: ``problems`` (check to count) and ``damage``."""
    from .reader import load_scanned

    try:
        log = load_scanned(s)
    except LogError as err:
        return {"problems": {"unreadable": 1}, "damage": [str(err)]}
    return {"problems": counts(log.problems), "damage": list(log.damage)}


def _details(c: SensorSpec | BehaviorSpec | EffectorSpec) -> dict[str, Any]:
    """What the reader took from the agent JSON, per kind: how the log was read."""
    if isinstance(c, EffectorSpec):
        return {"lo": c.lo, "hi": c.hi, "idle": {"rule": c.idle.rule, "value": c.idle.value},
                "trigger": c.trigger, "sensors": list(c.sensors)}  # fmt: skip
    if isinstance(c, BehaviorSpec):
        return {"latency_ns": c.latency_ns, "on_fault": c.on_fault, "enabled": c.enabled,
                "sensors": list(c.sensors), "rank": c.rank}  # fmt: skip
    return {"fields": dict(c.fields)}


def _last_message(s: Scan, topic: str) -> Any:
    """The decoded message of ``topic`` with the latest log time (None if there is none)."""
    cid = next((c for c, ch in s.channels.items() if ch.topic == topic), None)
    if cid is None:
        return None
    from mcap_protobuf.decoder import DecoderFactory

    ch = s.channels[cid]
    dec = DecoderFactory().decoder_for(ch.message_encoding, s.schemas.get(ch.schema_id))
    if dec is None:
        return None
    best: tuple[int, bytes] | None = None
    for b in iter_batches(s, {cid}):
        offs = b.offsets.get(cid)
        if offs is None or offs.size == 0:
            continue
        i = int(np.argmax(b.log_times[cid]))
        _t, data = message_at(b.raw, int(offs[i]))
        t = int(b.log_times[cid][i])
        if best is None or t >= best[0]:
            best = (t, data)
    return None if best is None else dec(best[1])


__all__ = ["MISSION_KEYS", "LogError", "summarize", "summarize_run"]
