"""``bbs info FILE``: what a log holds (any MCAP file; a bbs log gets the run too)."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import click

from . import main
from .output import dump_json, emit_text, format_option, output_option, printable, text_table


def _fmt_rate(r: float | None) -> str:
    return "-" if r is None else f"{r:.2f}"


def _mission_line(m: dict[str, Any]) -> str:
    parts = []
    if m.get("buoys_passed") is not None:
        total = m.get("buoys_total")
        parts.append(f"{m['buoys_passed']}/{total if total is not None else '?'} buoys passed")
    if m.get("collisions") is not None:
        parts.append(f"{m['collisions']} collisions")
    if m.get("docked") is not None:
        parts.append("docked" if m["docked"] else "not docked")
    return ", ".join(parts) if parts else "none recorded"


def _num(x: float) -> str:
    return f"{x:g}"


def details(c: dict[str, Any]) -> str:
    """A component's configuration in a few words: an effector's range and idle rule, a
    behavior's latency, fault rule and start state, a sensor's fields."""
    if c["kind"] == "effector":
        lo = "-inf" if c["lo"] is None or c["lo"] == float("-inf") else _num(c["lo"])
        hi = "inf" if c["hi"] is None or c["hi"] == float("inf") else _num(c["hi"])
        idle = c["idle"]
        rule = f"hold (initially {_num(idle['value'])})" if idle["rule"] == "hold" else (
            f"fixed {_num(idle['value'])}")  # fmt: skip
        return f"range [{lo}, {hi}], idle: {rule}"
    if c["kind"] == "behavior":
        text = f"latency {c['latency_ns'] / 1e6:g} ms, on fault: {c['on_fault']}"
        return text + ("" if c["enabled"] else ", off at start")
    fields = ", ".join(c.get("fields", {}))
    return f"fields: {fields[:60] + '...' if len(fields) > 60 else fields}"


def render_metadata(path: str, records: dict[str, dict[str, str]]) -> str:
    """The metadata records as written: JSON values indented, multi-line values (the
    scenario) verbatim."""
    lines = [f"{path}: {len(records)} metadata records"]
    for name, values in records.items():
        lines += ["", f"== {name}"]
        for k, v in values.items():
            text = v
            if v[:1] in "{[":
                with contextlib.suppress(json.JSONDecodeError):
                    text = json.dumps(json.loads(v), indent=2)
            if "\n" in text:
                lines.append(f"{k}:")
                lines += ["    " + ln if ln else "" for ln in text.splitlines()]
            else:
                lines.append(f"{k}: {text}")
    return "\n".join(lines)


def render_text(info: dict[str, Any]) -> str:
    return "\n".join(printable(line) for line in _render_text(info).split("\n"))


def _render_text(info: dict[str, Any]) -> str:
    lines = []
    state = "RECOVERED (the file was cut: the writer died)" if info["recovered"] else "whole"
    if info["damage"]:
        state = f"DAMAGED ({len(info['damage'])} damaged part(s) skipped)" + (
            "; " + state if info["recovered"] else "")  # fmt: skip
    if info["kind"] == "bbs":
        lines.append(
            f"{info['path']}: bbs log, format {info['format_version']}, written by bbs-replay "
            f"{info['package_version']}; {state}"
        )
    else:
        lines.append(f"{info['path']}: MCAP file, not a bbs log (no bbs.run metadata); {state}")
    if info["recovered"]:
        lines.append(f"recovery: {info['recovery_note']}")
    lines += [f"damage: {d}" for d in info["damage"]]
    comp = "/".join(info["compression"]) or "no chunks"
    lines.append(
        f"duration {info['duration_s']:.2f} s; {info['messages']:,} messages in "
        f"{info['chunks']} chunks ({comp}); {info['bytes']:,} bytes"
    )
    if info["kind"] == "bbs":
        lines.append(
            f"run: policy {info['policy']}, p_max {info['p_max']:g}, supersede "
            f"{'on' if info['supersede'] else 'off'}, seed {info['seed']}, clock {info['clock']}, "
            f"{info['run_duration_s']:.2f} s of {info['planned_duration_s']:.2f} s planned"
            + (", interrupted" if info["interrupted"] else "")
        )
        if info["scenario"]:
            lines.append(f"scenario: {info['scenario']}")
        lines.append(f"mission: {_mission_line(info['mission'])}")
        probs = info["problems"]
        lines.append(
            "contract: " + (", ".join(f"{k} {v}" for k, v in probs.items()) +
                            f" (bbs doctor {info['path']})" if probs else "kept (no problems)")
        )  # fmt: skip
        c = info["counts"]
        lines.append(
            f"counts: {c['votes']:,} votes, {c['outputs']:,} outputs, {c['readings']:,} "
            f"readings, {c['events']:,} events, {c['world']:,} world messages"
        )
        summ = info.get("summary") or {}
        for key, what in (("dropped", "dropped by the recorder"),
                          ("deadline_misses", "deadline misses")):  # fmt: skip
            counts = summ.get(key) or {}
            if counts:
                parts = ", ".join(f"{k} {v:,}" for k, v in sorted(counts.items()))
                lines.append(f"{what}: {sum(counts.values()):,} ({parts})")
        lines.append("")
        rows = [
            [x["name"], x["kind"],
             "on arrival" if x.get("trigger") == "arrival" else _fmt_rate(x["rate_hz"]),
             str(x["messages"]), _fmt_rate(x["measured_rate_hz"]), details(x)]
            for x in info["components"]
        ]  # fmt: skip
        lines.append(text_table(rows, ["component", "kind", "rate_hz", "messages", "msg/s",
                                       "configuration"]))  # fmt: skip
    lines.append("")
    rows = [
        [t["topic"], t["schema"], str(t["messages"]), _fmt_rate(t["rate_hz"])]
        for t in info["topics"]
    ]
    lines.append(text_table(rows, ["topic", "schema", "messages", "rate_hz"]))
    return "\n".join(lines)


@main.command("info")
@click.argument("log", type=click.Path(path_type=Path))
@click.option(
    "--metadata", "show_metadata", is_flag=True, default=False,
    help="Print the metadata records as written instead (the agent, the scenario, ...).",
)  # fmt: skip
@format_option(("text", "json"))
@output_option()
def info_cmd(log: Path, show_metadata: bool, fmt: str, output: Path | None) -> None:
    """What a log holds: duration, topics with counts and rates, components with their
    configuration (effector ranges and idle rules, behavior latencies and fault rules),
    policy, mission, whole or recovered. Any MCAP file gets a generic summary."""
    from recorders.info import summarize_run

    if show_metadata:
        from recorders.logtools import metadata_records

        records = metadata_records(log)
        if fmt == "json":
            dump_json({"path": str(log), "records": records}, output)
        else:
            emit_text(render_metadata(str(log), records), output)
        return
    info = summarize_run(log)
    if fmt == "json":
        dump_json(info, output)
    else:
        emit_text(render_text(info), output)
    if info["recovered"]:
        click.echo(printable(f"note: {log} is a recovered log: {info['recovery_note']}"),
                   err=True)  # fmt: skip
