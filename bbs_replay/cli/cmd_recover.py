"""``bbs recover LOG -o FIXED.mcap``: a whole file from a truncated or damaged one, its
``bbs.summary`` marked recovered (docs/log-format.md, "Recovery")."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import BBSError
from . import main
from .output import STDOUT, log_output_options, log_target, printable


@main.command("recover")
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(path_type=Path))
@log_output_options
@click.option(
    "--compression", type=click.Choice(["zstd", "lz4", "none"]), default="zstd",
    show_default=True, help="Chunk compression of the copy.",
)  # fmt: skip
def recover_cmd(log_path: Path, output: Path, force: bool, compression: str) -> None:
    """Write what can be read of LOG.mcap (a truncated or damaged file) as a whole MCAP file:
    every chunk that holds, message bytes unchanged, with fresh indexes, summary and footer;
    damaged parts are skipped and named. The copy's bbs.summary says recovered=true."""
    from recorders.recover import recover

    if output != STDOUT and output.resolve() == log_path.resolve():
        raise BBSError(f"-o {output}: is LOG itself; write the copy to another file")
    target = log_target(output, force)
    rec = recover(log_path, target, compression=compression)
    for d in rec.damage:
        click.echo(printable(f"skipped: {d}"), err=True)
    click.echo(
        printable(f"wrote {output}: {rec.messages:,} messages from {rec.chunks_read} chunks of "
                  f"{log_path}; its summary is marked recovered ({rec.note})"),
        err=output == STDOUT,
    )  # fmt: skip
