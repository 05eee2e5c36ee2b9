"""``bbs policies``: the fusion policies available, one line each."""

from __future__ import annotations

from pathlib import Path

import click

from ..policies import available
from . import main
from .output import dump_json, format_option, output_option, text_table, write_table


@main.command("policies")
@format_option()
@output_option()
def policies_cmd(fmt: str, output: Path | None) -> None:
    """List the fusion policies (built-in and from the bbs_replay.policies entry points)."""
    rows = [
        {
            "name": p.name,
            "summary": p.summary,
            "live_rule": p.live_rule,
            "supersede": "run" if p.supersede is None else ("on" if p.supersede else "off"),
        }
        for p in available()
    ]
    if fmt == "json":
        dump_json({"policies": rows}, output)
    elif fmt == "text":
        click.echo(text_table([[r["name"], r["summary"]] for r in rows], ["policy", "rule"]))
    else:
        write_table(rows, fmt, output)
