"""``bbs view``: a Rerun recording of a log, with a layout."""

from __future__ import annotations

import time
from pathlib import Path

import click

from ..errors import BBSError
from . import main
from .output import check_parent, warn_log, write_rrd_file
from .params import resolve_window, window_options


@main.command("view")
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="The .rrd to write (default: LOG.rrd beside the log).",
)
@click.option(
    "--policy",
    "policies",
    multiple=True,
    metavar="P",
    help="Overlay the output re-fused under P (repeatable).",
)
@window_options
@click.option("--spawn", is_flag=True, help="Also open a Rerun viewer (needs a display).")
def view_cmd(
    log_path: Path,
    output: Path | None,
    policies: tuple[str, ...],
    start: int | None,
    end: int | None,
    spawn: bool,
) -> None:
    """Write LOG.mcap as a Rerun recording: the canal map, votes and fused outputs per
    effector, fusion modes, behavior events and sensors."""
    from analyzers.rerun_view import describe_layout, write_rrd
    from recorders.reader import load

    from ..policies import get_policy

    for p in policies:
        get_policy(p)  # an unknown policy fails before any work
    out = output if output is not None else log_path.with_suffix(".rrd")
    if out.suffix != ".rrd":
        raise BBSError(f"-o {out}: the file name must end in .rrd")
    check_parent(out, "-o")
    t0 = time.perf_counter()
    log = load(log_path)
    t_load = time.perf_counter() - t0
    warn_log(log_path, log)
    t0 = time.perf_counter()
    window = resolve_window(log, start, end)
    paths = write_rrd_file(
        out, lambda: write_rrd(log, out, policies=policies, spawn=spawn, window=window)
    )
    t_write = time.perf_counter() - t0
    click.echo(f"wrote {out} ({len(paths)} entities; load {t_load:.2f} s, write {t_write:.2f} s)")
    click.echo(f"layout: {describe_layout(log)}")
    click.echo(f"open it with: rerun {out}")
