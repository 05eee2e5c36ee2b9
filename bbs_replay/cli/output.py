"""Rendering of command results: text tables, JSON, CSV and Parquet.

Every table-printing command takes ``--format``; JSON keys are documented in
``docs/json-outputs.md``. CSV and Parquet are written with polars.
"""

from __future__ import annotations

import io
import json
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import click

from ..errors import BBSError, WriteError
from ..runlog import nulls_for_non_finite

FORMATS_TABLE = ("text", "json", "csv", "parquet")

# control characters (C0, DEL, C1) and the bidirectional overrides, which a file's text could
# use to rewrite or hide what a terminal shows
_CONTROLS = {c: f"\\x{c:02x}" for c in (*range(32), *range(127, 160))}
_CONTROLS |= {ord("\r"): "\\r", ord("\n"): "\\n", ord("\t"): "\\t"}
_CONTROLS |= {c: f"\\u{c:04x}" for c in (*range(0x202A, 0x202F), *range(0x2066, 0x206A))}


def printable(text: str) -> str:
    """``text`` with control characters escaped (``\\r``, ``\\x1b``, ...): an error message
    or warning never echoes raw control characters from a file."""
    return text.translate(_CONTROLS)


def warn(message: str) -> None:
    """One ``warning: ...`` line on stderr, control characters escaped."""
    click.echo("warning: " + printable(message), err=True)


def warn_log(path: object, log: Any) -> None:
    """The warnings a command that reads a log owes its user: recovered, damaged, or
    breaking the contract (one line each; ``bbs doctor`` has the details)."""
    if log.recovered:
        warn(f"{path}: {log.recovery_note}")
    for note in log.damage:
        warn(f"{path}: {note}")
    shown = [p for p in log.problems if p.check not in _DAMAGE_CHECKS]
    for p in shown[:8]:
        warn(f"{path}: breaks the log contract: {p} (bbs doctor has the list)")
    if len(shown) > 8:
        warn(f"{path}: {len(shown) - 8} more contract problems (bbs doctor {path})")


# problems that ``log.damage`` or the recovery note already states
_DAMAGE_CHECKS = frozenset({"chunk_crc", "chunk_damaged", "chunk_duplicate", "message_index",
                            "summary", "data_crc", "unreadable", "recovered"})  # fmt: skip


def format_option(choices: Sequence[str] = FORMATS_TABLE) -> Callable[[Any], Any]:
    return click.option(
        "--format",
        "fmt",
        type=click.Choice(list(choices)),
        default="text",
        show_default=True,
        help="Output format.",
    )


#: ``-o -``: standard output
STDOUT = Path("-")


def is_stdout(path: Path | None) -> bool:
    return path is None or path == STDOUT


def output_option() -> Callable[[Any], Any]:
    return click.option(
        "-o",
        "--output",
        "output",
        type=click.Path(dir_okay=False, allow_dash=True, path_type=Path),
        default=None,
        help="Write to this file instead of stdout (required for parquet; - is stdout).",
    )


def log_output_options(fn: Any) -> Any:
    """``-o FILE`` for a command that writes a log (``-`` is standard output, not a terminal)
    and ``--force`` to overwrite an existing file; :func:`log_target` checks them."""
    fn = click.option(
        "--force", is_flag=True, default=False, help="Overwrite the -o file if it exists."
    )(fn)
    return click.option(
        "-o", "--output", "output", required=True,
        type=click.Path(dir_okay=False, allow_dash=True, path_type=Path),
        help="The .mcap file to write (- for standard output).",
    )(fn)  # fmt: skip


def log_target(path: Path, force: bool) -> Path | BinaryIO:
    """Where a log goes: the binary standard output for ``-`` (refused on a terminal), else
    ``path``, refused when it exists and ``force`` is off, or when its directory is missing.
    Checked before any work."""
    if path == STDOUT:
        stream = _binary_stdout()
        if stream.isatty():
            raise BBSError("-o -: refusing to write a binary log to a terminal; redirect it")
        return stream
    check_parent(path, "-o")
    if path.is_dir():
        raise BBSError(f"-o {path}: is a directory")
    if path.exists() and not force:
        raise BBSError(f"-o {path}: the file exists; pass --force to overwrite it")
    return path


def _binary_stdout() -> BinaryIO:
    return sys.stdout.buffer


def check_parent(path: Path, option: str) -> None:
    """Refuse an output path whose directory does not exist, before any work."""
    if path != STDOUT and not path.parent.is_dir():
        raise BBSError(f"{option} {path}: no such directory {str(path.parent)!r}")


def emit_text(text: str, output: Path | None) -> None:
    """``text`` (ending in a newline or not) to ``output``, or stdout."""
    if not text.endswith("\n"):
        text += "\n"
    if is_stdout(output):
        click.echo(text, nl=False)
        return
    assert output is not None
    check_parent(output, "-o")
    write_text(output, text)


def write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path``; a full disk or another write error is a
    :class:`WriteError` naming the file and the cause."""
    try:
        path.write_text(text)
    except OSError as err:
        raise WriteError(path, err) from err


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` (a :class:`WriteError` naming the file on failure)."""
    try:
        path.write_bytes(data)
    except OSError as err:
        raise WriteError(path, err) from err


def write_rrd_file(path: Path, write: Callable[[], Any]) -> Any:
    """Run ``write`` (which writes the Rerun recording ``path``); a write error there (a full
    disk) is a :class:`WriteError` naming the file."""
    try:
        return write()
    except (OSError, RuntimeError) as err:
        raise WriteError(path, err) from err


def json_text(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON (NaN and infinities as null)."""
    return json.dumps(nulls_for_non_finite(obj), indent=indent, sort_keys=False)


def dump_json(obj: Any, output: Path | None = None) -> None:
    emit_text(json_text(obj), output)


def write_table(rows: Sequence[Mapping[str, Any]], fmt: str, output: Path | None) -> None:
    """Write ``rows`` as CSV or Parquet (polars)."""
    import polars as pl

    df = pl.DataFrame(list(rows)) if rows else pl.DataFrame()
    write_frame(df, fmt, output)


def write_frame(df: Any, fmt: str, output: Path | None) -> None:
    """A polars frame as CSV or Parquet, to ``output`` or (``-o -``) standard output."""
    if output is not None:
        check_parent(output, "-o")
    if fmt == "csv":
        if output is None or is_stdout(output):
            click.echo(df.write_csv(), nl=False)
        else:
            write_bytes(output, df.write_csv().encode())
    elif fmt == "parquet":
        if output is None:
            raise BBSError("--format parquet needs -o FILE (or -o - for standard output)")
        if output == STDOUT:
            stream = _binary_stdout()
            if stream.isatty():
                raise BBSError("-o -: refusing to write Parquet to a terminal; redirect it")
            buf = io.BytesIO()
            df.write_parquet(buf)
            stream.write(buf.getvalue())
            stream.flush()
        else:  # encoded in memory: polars' own file errors do not always say why
            buf = io.BytesIO()
            df.write_parquet(buf)
            write_bytes(output, buf.getvalue())
    else:
        raise BBSError(f"format {fmt!r} is not a table format")


def text_table(rows: Sequence[Sequence[str]], header: Sequence[str]) -> str:
    """A plain aligned table: numbers right-aligned, text left-aligned."""
    widths = [len(h) for h in header]
    for r in rows:
        for i, cell in enumerate(r):
            widths[i] = max(widths[i], len(cell))

    def is_num(s: str) -> bool:
        try:
            float(s.rstrip("%"))
        except ValueError:
            return False
        return True

    def line(cells: Sequence[str]) -> str:
        out = []
        for i, c in enumerate(cells):
            out.append(c.rjust(widths[i]) if is_num(c) else c.ljust(widths[i]))
        return "  ".join(out).rstrip()

    lines = [line(header), "  ".join("-" * w for w in widths)]
    lines += [line(r) for r in rows]
    return "\n".join(lines)
