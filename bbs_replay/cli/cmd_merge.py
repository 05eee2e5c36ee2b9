"""``bbs merge A B ... -o OUT``: pieces of one run joined into one log."""

from __future__ import annotations

from pathlib import Path

import click

from . import main
from .output import STDOUT, log_output_options, log_target


@main.command("merge")
@click.argument("logs", metavar="LOG.mcap...", nargs=-1, required=True,
                type=click.Path(path_type=Path))  # fmt: skip
@log_output_options
@click.option(
    "--compression", type=click.Choice(["zstd", "lz4", "none"]), default="zstd",
    show_default=True, help="Chunk compression.",
)  # fmt: skip
def merge_cmd(logs: tuple[Path, ...], output: Path, force: bool, compression: str) -> None:
    """Join pieces of ONE run (bbs filter windows or selections of it, any order, overlapping
    or not) into one log holding each record once.

    Logs of different runs are refused: a bbs log is one run, with one agent and one
    sequence of votes, and mixing the votes of two runs into one fusion means nothing.
    Compare runs with bbs replay or bbs report on each.
    """
    from recorders.logtools import merge_logs

    target = log_target(output, force)
    done = merge_logs(list(logs), target, compression=compression)
    c = done.counts
    click.echo(
        f"wrote {output} from {len(logs)} pieces: {c['votes']} votes, {c['outputs']} outputs, "
        f"{c['readings']} readings, {c['events']} events, {c['world']} world states",
        err=output == STDOUT,
    )
