"""``bbs filter LOG -o OUT``: a window and a selection of a log, as a log of its own."""

from __future__ import annotations

from pathlib import Path

import click

from ..timeutil import to_seconds
from . import main
from .output import STDOUT, log_output_options, log_target
from .params import build_selection, selection_options


@main.command("filter")
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(path_type=Path))
@selection_options
@log_output_options
@click.option(
    "--compression", type=click.Choice(["zstd", "lz4", "none"]), default="zstd",
    show_default=True, help="Chunk compression.",
)  # fmt: skip
def filter_cmd(
    log_path: Path,
    start: int | None,
    end: int | None,
    behaviors: tuple[str, ...],
    effectors: tuple[str, ...],
    topics: tuple[str, ...],
    output: Path,
    force: bool,
    compression: str,
) -> None:
    """Write a window and a selection of LOG.mcap as a whole bbs log, with a bbs.filter
    metadata record saying what was kept. Times stay those of the original.

    The votes that arrived before the window and may still count in it are kept too, so
    that bbs replay of the filtered log gives the rows of bbs replay --start/--end of the
    original (docs/log-format.md says when this is exact).
    """
    from recorders.logtools import filter_log
    from recorders.reader import load

    target = log_target(output, force)
    log = load(log_path)
    sel = build_selection(log, start, end, behaviors, effectors, topics)
    done = filter_log(log_path, target, sel, compression=compression, log=log)
    c = done.counts
    window = ""
    if sel.start_ns is not None or sel.end_ns is not None:
        a = "start" if sel.start_ns is None else f"{to_seconds(sel.start_ns - log.start_ns):g} s"
        b = "end" if sel.end_ns is None else f"{to_seconds(sel.end_ns - log.start_ns):g} s"
        window = f" window [{a}, {b}),"
    click.echo(
        f"wrote {output}:{window} {c['votes']} votes ({done.carried} carried in from before "
        f"the window), {c['outputs']} outputs, {c['readings']} readings, {c['events']} events, "
        f"{c['world']} world states",
        err=output == STDOUT,
    )
