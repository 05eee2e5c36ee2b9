"""``bbs resim LOG.mcap --policy P``: re-simulate a log closed-loop from its own metadata."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from ..errors import BBSError
from . import main
from .missions import MISSION_HEADER, mission_row
from .output import check_parent, dump_json, format_option, text_table, write_table
from .params import build_what_if, trust_option, what_if_options

MISSION_KEYS = ("buoys_passed", "buoys_total", "buoys_missed", "collisions", "docked",
                "time_to_finish_s", "min_clearance_m", "path_length_m")  # fmt: skip


@main.command("resim")
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(path_type=Path))
@click.option(
    "--policy",
    "policies",
    multiple=True,
    metavar="P",
    help="Policy to re-simulate under (repeatable). Default: the log's live policy.",
)
@what_if_options
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write the re-simulated run to this .mcap (one --policy).",
)
@click.option("--force", is_flag=True, default=False, help="Overwrite the -o file if it exists.")
@click.option(
    "--table",
    "table_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write the table here (csv, parquet) instead of stdout.",
)
@format_option()
@trust_option
def resim_cmd(
    log_path: Path,
    policies: tuple[str, ...],
    output: Path | None,
    force: bool,
    table_path: Path | None,
    fmt: str,
    trust_log_policy: bool,
    **what_if_args: Any,
) -> None:
    """Re-simulate LOG.mcap closed-loop (its scenario, seed and duration, from its bbs.run
    metadata) under other policies and what-if changes, and compare the mission metrics
    with the live run. Unlike replay, the boat follows the new outputs."""
    from recorders.reader import load
    from recorders.recorder import McapRecorder

    from ..fleet import resimulate_log, scenario_of
    from ..policies import get_policy, logged_policy

    what_if = build_what_if(**what_if_args)  # the options of what_if_options
    if fmt == "parquet" and table_path is None:
        raise BBSError("--format parquet needs --table FILE")
    if table_path is not None:
        check_parent(table_path, "--table")
    log = load(log_path)
    pols = [get_policy(p).name for p in dict.fromkeys(policies)] or [
        logged_policy(log.config.policy, trust=trust_log_policy).name
    ]
    if output is not None:
        if len(pols) > 1:
            raise BBSError("-o writes one log: give one --policy with it")
        check_parent(output, "-o")
        if output.exists() and not force:
            raise BBSError(f"-o {output}: the file exists; pass --force to overwrite it")
    # not a simulated log, or one whose scenario names an untrusted module: fail before any run
    scenario_of(log, str(log_path), trust=trust_log_policy)
    if log.recovered:
        click.echo(f"warning: {log_path}: {log.recovery_note}", err=True)
    live = dict(log.mission or {})
    rows: list[dict[str, Any]] = [_row("live", log.config.policy, live)]
    for p in pols:
        res = resimulate_log(
            log,
            policy=p,
            what_if=what_if,
            geometry_sink=None
            if output is None
            else (lambda geo: McapRecorder(output, geometry=geo)),
            what=str(log_path),
            trust=trust_log_policy,
        )
        rows.append(_row("resim", p, res.mission))
    if fmt == "json":
        dump_json({
            "log": str(log_path),
            "live_policy": log.config.policy,
            "seed": log.config.seed,
            "closed_loop": True,
            "what_if": what_if.describe(),
            "output": None if output is None else str(output),
            "rows": rows,
        }, table_path)  # fmt: skip
    elif fmt == "text":
        click.echo(render_text(str(log_path), log.config.seed, what_if.describe(), rows, output))
    else:
        write_table(rows, fmt, table_path)


def _row(run: str, policy: str, m: dict[str, Any]) -> dict[str, Any]:
    return {"run": run, "policy": policy, **{k: m.get(k) for k in MISSION_KEYS}}


def render_text(
    path: str, seed: int, what_if: list[str], rows: list[dict[str, Any]], output: Path | None
) -> str:
    lines = [f"closed-loop re-simulation of {path} (seed {seed})"]
    if what_if:
        lines.append("what-if: " + "; ".join(what_if))
    table = [mission_row(f"{r['run']}: {r['policy']}", r) for r in rows]
    lines += ["", text_table(table, ["run: " + MISSION_HEADER[0], *MISSION_HEADER[1:]])]
    if output is not None:
        lines.append(f"\n-> {output}")
    return "\n".join(lines)
