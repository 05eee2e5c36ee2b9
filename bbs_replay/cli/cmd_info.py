"""``bbs info FILE``: what a log holds (any MCAP file; a bbs log gets the run too)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from . import main
from .output import dump_json, format_option, output_option, text_table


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


def render_text(info: dict[str, Any]) -> str:
    lines = []
    state = "RECOVERED (the writer died)" if info["recovered"] else "whole"
    if info["kind"] == "bbs":
        lines.append(
            f"{info['path']}: bbs log, format {info['format_version']}, written by bbs-replay "
            f"{info['package_version']}; {state}"
        )
    else:
        lines.append(f"{info['path']}: MCAP file, not a bbs log (no bbs.run metadata); {state}")
    if info["recovered"]:
        lines.append(f"recovery: {info['recovery_note']}")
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
            [x["name"], x["kind"], _fmt_rate(x["rate_hz"]), str(x["messages"]),
             _fmt_rate(x["measured_rate_hz"])]
            for x in info["components"]
        ]  # fmt: skip
        lines.append(text_table(rows, ["component", "kind", "rate_hz", "messages", "msg/s"]))
    lines.append("")
    rows = [
        [t["topic"], t["schema"], str(t["messages"]), _fmt_rate(t["rate_hz"])]
        for t in info["topics"]
    ]
    lines.append(text_table(rows, ["topic", "schema", "messages", "rate_hz"]))
    return "\n".join(lines)


@main.command("info")
@click.argument("log", type=click.Path(path_type=Path))
@format_option(("text", "json"))
@output_option()
def info_cmd(log: Path, fmt: str, output: Path | None) -> None:
    """What a log holds: duration, topics with counts and rates, components, policy, mission,
    whole or recovered. Any MCAP file gets a generic summary."""
    from recorders.info import summarize_run

    info = summarize_run(log)
    if fmt == "json":
        dump_json(info, output)
    else:
        text = render_text(info)
        if output is None:
            click.echo(text)
        else:
            output.write_text(text + "\n")
    if info["recovered"]:
        click.echo(f"note: {log} is a recovered log: {info['recovery_note']}", err=True)
