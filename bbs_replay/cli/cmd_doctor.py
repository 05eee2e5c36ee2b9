"""``bbs doctor LOG``: the log contract checked record by record, each problem counted with
its first example; exit 1 on any (docs/log-format.md, "What bbs doctor checks")."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from ..logcheck import CHECKS
from . import main
from .output import dump_json, emit_text, format_option, output_option, printable, text_table


def doctor(path: Path) -> dict[str, Any]:
    """The doctor's findings as data (the JSON of ``bbs doctor``)."""
    from recorders.reader import load

    log = load(path)
    problems = [
        {"check": p.check, "count": p.count, "example": p.example,
         "meaning": CHECKS.get(p.check, "")}
        for p in log.problems
    ]  # fmt: skip
    return {
        "log": str(path),
        "ok": not problems and not log.damage and not log.recovered,
        "recovered": log.recovered,
        "recovery_note": log.recovery_note,
        "damage": list(log.damage),
        "checked": {
            "votes": log.votes.height,
            "outputs": log.outputs.height,
            "readings": sum(df.height for df in log.readings.values()),
            "events": log.events.height,
        },
        "problems": problems,
    }


@main.command("doctor")
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(path_type=Path))
@format_option(("text", "json"))
@output_option()
def doctor_cmd(log_path: Path, fmt: str, output: Path | None) -> None:
    """Check LOG.mcap against the log contract, record by record: CRCs and indexes, vote
    rules, seq order, names, times, modes, the agent description. Each problem is counted
    with its first example; the exit status is 1 if there is any."""
    rep = doctor(log_path)
    if fmt == "json":
        dump_json(rep, output)
    else:
        c = rep["checked"]
        lines = [
            f"{log_path}: {c['votes']:,} votes, {c['outputs']:,} outputs, {c['readings']:,} "
            f"readings, {c['events']:,} events checked"
        ]
        if rep["recovered"]:
            lines.append(f"recovered: {rep['recovery_note']}")
        lines += [f"damage: {d}" for d in rep["damage"]]
        if rep["problems"]:
            rows = [[p["check"], str(p["count"]), p["example"]] for p in rep["problems"]]
            lines += ["", text_table(rows, ["check", "count", "first example"]), ""]
            lines += [f"{p['check']}: {p['meaning']}" for p in rep["problems"]]
        else:
            lines.append("the log keeps the contract")
        emit_text("\n".join(printable(line) for line in lines) + "\n", output)
    if not rep["ok"]:
        raise SystemExit(1)
