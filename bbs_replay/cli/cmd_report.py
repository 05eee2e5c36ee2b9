"""``bbs report``: behavior influence per effector and behavior (``docs/analyzers.md``)."""

from __future__ import annotations

from pathlib import Path

import click

from . import main
from .output import dump_json, emit_text, format_option, output_option, warn, warn_log, write_table
from .params import trust_option, window_options


@main.command("report")
@click.argument("log_paths", metavar="LOG.mcap...", nargs=-1, required=True)
@window_options
@click.option(
    "--policy",
    "policies",
    multiple=True,
    metavar="P",
    help="Also re-fuse under policy P and report its influence table (repeatable).",
)
@click.option(
    "--effector", "effectors", multiple=True, metavar="E", help="Only these effectors (repeatable)."
)
@click.option("--no-shapley", is_flag=True, default=False, help="Skip the Shapley values.")
@format_option(("text", "markdown", "json", "csv", "parquet", "html"))
@output_option()
@trust_option
@click.option(
    "--fleet",
    "fleet_table",
    is_flag=True,
    default=False,
    help="Several logs, csv/parquet: write the fleet aggregate, not the rows per log.",
)
@click.option(
    "--workers",
    type=int,
    default=None,
    metavar="N",
    help="Several logs: local worker processes (default: up to all cores).",
)
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Several logs: run on a Dask cluster, e.g. tcp://HOST:8786.")  # fmt: skip
def report_cmd(
    log_paths: tuple[str, ...],
    start: int | None,
    end: int | None,
    policies: tuple[str, ...],
    effectors: tuple[str, ...],
    no_shapley: bool,
    fmt: str,
    output: Path | None,
    trust_log_policy: bool,
    fleet_table: bool,
    workers: int | None,
    scheduler: str | None,
) -> None:
    """Who steered: the influence of each behavior on each effector of LOG.mcap.

    Given several logs, a folder (every .mcap below it) or a glob, it reports a row per log,
    effector and behavior and the fleet aggregate (mean and spread of each share) per
    effector, behavior and policy, on a local pool or a Dask cluster (docs/sweeps.md).

    Per effector and behavior: presence, weight share, overrides, suppressed zero-priority
    votes, leave-one-out effect, exact Shapley values, vote rate; per effector: disagreement,
    chatter and fusion modes; the mission and its legs; and the seed's claim (vote rate
    against influence without lifetimes, without supersede, and with both). CSV and Parquet
    hold the influence rows; HTML is one self-contained page with the same numbers and
    plots of the outputs and the influence over time (-o report.html).
    """
    from analyzers.render import render
    from analyzers.report import analyze_report
    from recorders.reader import load

    if fmt == "parquet" and output is None:
        raise click.UsageError("--format parquet needs -o FILE (or -o - for standard output)")
    one = log_paths[0]
    if len(log_paths) > 1 or Path(one).is_dir() or set("*?[") & set(one):
        if fmt == "html":
            raise click.UsageError("--format html reports one log")
        from .report_many import report_many_cmd

        report_many_cmd(log_paths, policies, effectors, start, end, not no_shapley,
                        fmt, output, fleet_table, workers, scheduler,
                        trust_log_policy)  # fmt: skip
        return
    log_path = Path(log_paths[0])
    log = load(log_path)
    t0 = int(log.start_ns)
    data = analyze_report(
        log,
        policies=list(policies),
        start_ns=None if start is None else t0 + start,
        end_ns=None if end is None else t0 + end,
        effectors=list(dict.fromkeys(effectors)) or None,
        shapley=not no_shapley,
        trust_log_policy=trust_log_policy,
    )
    rep = data.report
    rep["log"] = str(log_path)
    warn_log(log_path, log)
    for e in rep["policy_errors"]:
        warn(
            f"policy {e['policy']!r} failed on {e['errors']} of {e['ticks']} tick(s) "
            f"of {e['effector']!r} (held idle there): {e['first_error']}"
        )
    if fmt == "json":
        dump_json(rep, output)
    elif fmt == "html":
        import gc

        # what the process holds now lives until it exits: matplotlib's import and drawing
        # (a hundred thousand new objects) need not have the collector walk it again
        gc.freeze()
        from analyzers.html import report_html

        emit_text(report_html(data, log), output)
    elif fmt in ("text", "markdown"):
        emit_text(render(rep, markdown=fmt == "markdown"), output)
    else:
        write_table(rep["rows"], fmt, output)
