"""``bbs sweep``: a grid of closed-loop runs (seeds x policies x settings), on a local pool or
a Dask cluster, to a Parquet dataset and a summary per policy and setting."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path
from typing import Any

import click

from ..errors import BBSError
from ..timeutil import NS_PER_S
from . import main
from .output import dump_json, format_option, text_table, write_table
from .params import Duration


@main.command("sweep")
@click.option(
    "--scenario", default="default", show_default=True,
    help="A built-in scenario name or a scenario .toml file.",
)  # fmt: skip
@click.option("--seeds", default=None, metavar="LIST",
              help="Seeds, e.g. 0-999 or 0,3,5-9 (default: the scenario's).")  # fmt: skip
@click.option(
    "--policy", "policies", multiple=True, metavar="P",
    help="Fusion policy (repeatable; default: the scenario's).",
)  # fmt: skip
@click.option(
    "--set", "sets", multiple=True, metavar="KEY=V1[,V2...]",
    help="Sweep a scenario key over values, e.g. behaviors.track_buoy.priority=10,20,40 or "
    "world.buoys[2].x=40,50 (repeatable: the product).",
)  # fmt: skip
@click.option("--duration", type=Duration(minimum=1), default=None,
              help="Simulated time per run, e.g. 30s (default: the scenario's).")  # fmt: skip
@click.option(
    "-o", "--out", "out_dir", required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="The sweep's folder: its runs dataset, its logs; rerun to finish it.",
)  # fmt: skip
@click.option("--keep-logs", is_flag=True, default=False, help="Keep each run's .mcap in OUT/logs.")
@click.option("--no-influence", is_flag=True, default=False,
              help="Skip the per-behavior influence columns (faster).")  # fmt: skip
@click.option("--workers", type=int, default=None, metavar="N",
              help="Local worker processes (default: all cores; 0: in this process).")  # fmt: skip
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Run on a Dask cluster instead, e.g. tcp://HOST:8786.")  # fmt: skip
@format_option(("text", "json", "csv", "parquet", "html"))
def sweep_cmd(
    scenario: str,
    seeds: str | None,
    policies: tuple[str, ...],
    sets: tuple[str, ...],
    duration: int | None,
    out_dir: Path,
    keep_logs: bool,
    no_influence: bool,
    workers: int | None,
    scheduler: str | None,
    fmt: str,
) -> None:
    """Run every seed x policy x setting closed-loop and summarize per policy and setting:
    success rate (all buoys, no collision, docked) with a 95% Wilson interval, runs that
    collided, time to dock (median and quartiles), minimum clearance.

    Each finished run is a row of OUT/runs/*.parquet; interrupting keeps them, and running
    the same command again does only the missing runs. --format parquet writes
    OUT/summary.parquet; --format html writes OUT/summary.html, a self-contained page with
    the success rates and their intervals, and the distributions of time to finish and
    minimum clearance, plotted.
    """
    from .. import get_policy
    from ..fleet import Grid, make_executor, parse_seeds, parse_settings, run_sweep
    from ..sim import load_scenario
    from ..stop import signal_name, stop_on_signals

    if duration is not None and duration >= 10**9 * NS_PER_S:
        raise BBSError(f"--duration must be under 1e9 s, got {duration / NS_PER_S:g} s")
    if workers is not None and workers < 0:
        raise BBSError(f"--workers must be >= 0, got {workers}")
    if out_dir.exists() and not out_dir.is_dir():
        raise BBSError(f"-o {out_dir}: not a folder")
    sc = load_scenario(scenario)
    seed_list = parse_seeds(seeds) if seeds is not None else [sc.seed]
    pols = list(dict.fromkeys(get_policy(p).name for p in policies)) or [sc.policy]
    grid = Grid.build(
        sc, seed_list, pols, parse_settings(sets),
        duration,
    )  # fmt: skip
    grid.scenarios()  # every setting validated before a pool starts
    executor = make_executor(workers, scheduler)
    bar: Any = None

    def on_start(todo: int, done: int) -> None:
        nonlocal bar
        total = todo + done
        click.echo(f"sweep of {total} runs on {executor.label}: {done} already done, "
                   f"{todo} to run -> {out_dir}", err=True)  # fmt: skip
        if todo:
            bar = click.progressbar(length=todo, label="runs", file=sys.stderr, show_eta=True,
                                    show_pos=True)  # fmt: skip
            bar.__enter__()

    # SIGTERM (a supervisor, a cluster's job scheduler), SIGHUP (a closed terminal) and Ctrl-C
    # all stop the sweep as Ctrl-C does: the driver waits on the pool, so each raises at once
    # (Stopped is a KeyboardInterrupt); run_sweep keeps the finished rows and stops the pool
    with stop_on_signals() as flag:
        flag.raise_on_signal()
        try:
            res = run_sweep(
                grid, out_dir, executor, keep_logs=keep_logs, influence=not no_influence,
                on_start=on_start,
                on_row=lambda _row: bar.update(1) if bar is not None else None,
            )  # fmt: skip
        finally:
            if bar is not None:
                bar.__exit__(None, None, None)
    if res.interrupted:
        how = f" by {signal_name(flag.signum)}" if flag.signum else ""
        click.echo(
            f"interrupted{how}: {res.skipped + res.ran} of {res.total} runs are in {out_dir}; "
            "run the same command again to finish",
            err=True,
        )
        sys.exit(flag.exit_status or 130)
    if res.errors:
        click.echo(f"warning: {res.errors} run(s) failed twice; their rows hold the error",
                   err=True)  # fmt: skip
    click.echo(f"{res.ran} runs in {res.wall_s:.1f} s", err=True)
    if fmt == "json":
        dump_json({
            "out": str(out_dir), "grid": grid.describe(), "total": res.total,
            "skipped": res.skipped, "ran": res.ran, "errors": res.errors,
            "wall_s": res.wall_s, "executor": res.executor, "summary": res.summary,
        })  # fmt: skip
    elif fmt == "text":
        click.echo(render_text(res))
    elif fmt == "html":
        page = out_dir / "summary.html"
        page.write_text(render_html(res), encoding="utf-8")
        click.echo(render_text(res))
        click.echo(f"page -> {page}", err=True)
    else:
        path = out_dir / "summary.parquet" if fmt == "parquet" else None
        write_table(res.summary, fmt, path)
        if path is not None:
            click.echo(f"summary -> {path}", err=True)


def _span(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ",".join(map(str, seeds)) if len(seeds) <= 12 else f"{len(seeds)} seeds"


def render_html(res: Any) -> str:
    """The sweep's page (``analyzers.html.sweep_html``): the summary and the run rows' keys
    it plots."""
    from analyzers.html import RUN_KEYS, sweep_html

    from ..fleet.summary import verdict

    g = res.grid.describe()
    runs = [{k: r.get(k) for k in RUN_KEYS} for r in res.rows]
    about = [
        ("scenario", str(g["scenario"])),
        ("seeds", _span(list(g["seeds"]))),
        ("policies", ", ".join(g["policies"])),
        ("settings", "; ".join(s or "(the scenario's)" for s in g["settings"])),
        ("dataset", str(res.out_dir / "runs")),
        ("executor", str(res.executor)),
    ]
    return sweep_html(runs, res.summary, title=f"Sweep of {g['scenario']!r}", about=about,
                      notes=verdict(res.summary))  # fmt: skip


def render_text(res: Any) -> str:
    from ..fleet.summary import summary_table, verdict

    g = res.grid.describe()
    seeds = g["seeds"]
    span = f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else "..."
    lines = [
        f"sweep of {g['scenario']!r}: {len(seeds)} seeds ({span}) x {len(g['policies'])} "
        f"policies x {len(g['settings'])} settings = {res.total} runs",
        f"dataset: {res.out_dir / 'runs'}",
        "",
        text_table(*summary_table(res.summary)),
    ]
    v = verdict(res.summary)
    if v:
        lines.append("")
        lines += [textwrap.fill(x, 100, subsequent_indent="  ") for x in v]
    return "\n".join(lines)
