"""``bbs report`` over several logs, a folder or a glob (``bbs_replay.fleet.report_many``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import click

from .output import dump_json, text_table, write_table


def report_many_cmd(
    specs: tuple[str, ...],
    policies: tuple[str, ...],
    effectors: tuple[str, ...],
    start_off_ns: int | None,
    end_off_ns: int | None,
    shapley: bool,
    fmt: str,
    output: Path | None,
    fleet_table: bool,
    workers: int | None,
    scheduler: str | None,
    trust_log_policy: bool = False,
) -> None:
    from ..fleet import find_logs, make_executor, report_many

    paths = find_logs(specs)
    if workers is None and scheduler is None:
        workers = 0 if len(paths) < 4 else min(len(paths), os.cpu_count() or 1)
    executor = make_executor(workers, scheduler)
    try:
        rep = report_many(
            paths, policies=policies, effectors=list(dict.fromkeys(effectors)),
            start_off_ns=start_off_ns, end_off_ns=end_off_ns, shapley=shapley,
            executor=executor, trust_log_policy=trust_log_policy,
        )  # fmt: skip
    finally:
        executor.close()
    for e in rep["errors"]:
        click.echo(f"warning: {e['log']}: {e['error']}", err=True)
    for log in rep["logs"]:
        if log["recovered"]:
            click.echo(f"warning: {log['log']}: recovered from a damaged file", err=True)
    if fmt == "json":
        dump_json(rep, output)
    elif fmt in ("text", "markdown"):
        text = render_text(rep)
        if output is None:
            click.echo(text)
        else:
            output.write_text(text + "\n")
    else:
        write_table(rep["fleet"] if fleet_table else rep["rows"], fmt, output)


def _ms(mean: Any, sd: Any) -> str:
    if mean is None:
        return "-"
    return f"{mean:.3f}" + ("" if sd is None else f" ±{sd:.3f}")


def render_text(rep: dict[str, Any]) -> str:
    logs = rep["logs"]
    docked = sum(1 for x in logs if x["docked"])
    collided = sum(1 for x in logs if x["collisions"])
    lines = [f"fleet report over {len(logs)} logs"
             + (f" ({len(rep['errors'])} unreadable)" if rep["errors"] else "")]  # fmt: skip
    if any(x["docked"] is not None for x in logs):
        lines.append(f"mission: docked in {docked} of {len(logs)}, collided in {collided}")
    table = [
        [r["effector"], r["behavior"], r["policy"], str(r["logs"]),
         _ms(r["presence_mean"], r["presence_sd"]),
         _ms(r["weight_share_mean"], r["weight_share_sd"]),
         _ms(r["override_share_mean"], r["override_share_sd"])]
        for r in rep["fleet"]
    ]  # fmt: skip
    header = ["effector", "behavior", "policy", "logs", "presence", "weight share",
              "override share"]  # fmt: skip
    lines += ["", "mean ±sd over the logs:", text_table(table, header)]
    return "\n".join(lines)
