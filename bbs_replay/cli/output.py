"""Rendering of command results: text tables, JSON, CSV and Parquet.

Every table-printing command takes ``--format``; JSON keys are documented in
``docs/json-outputs.md``. CSV and Parquet are written with polars.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import click

from ..errors import BBSError

FORMATS_TABLE = ("text", "json", "csv", "parquet")


def format_option(choices: Sequence[str] = FORMATS_TABLE) -> Callable[[Any], Any]:
    return click.option(
        "--format",
        "fmt",
        type=click.Choice(list(choices)),
        default="text",
        show_default=True,
        help="Output format.",
    )


def output_option() -> Callable[[Any], Any]:
    return click.option(
        "-o",
        "--output",
        "output",
        type=click.Path(dir_okay=False, path_type=Path),
        default=None,
        help="Write to this file instead of stdout (required for parquet).",
    )


def check_parent(path: Path, option: str) -> None:
    """Refuse an output path whose directory does not exist, before any work."""
    if not path.parent.is_dir():
        raise BBSError(f"{option} {path}: no such directory {str(path.parent)!r}")


def _clean(obj: Any) -> Any:
    """JSON has no NaN/inf: write them as null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj


def dump_json(obj: Any, output: Path | None = None) -> None:
    text = json.dumps(_clean(obj), indent=2, sort_keys=False)
    if output is not None:
        check_parent(output, "-o")
    if output is None:
        click.echo(text)
    else:
        output.write_text(text + "\n")


def write_table(rows: Sequence[Mapping[str, Any]], fmt: str, output: Path | None) -> None:
    """Write ``rows`` as CSV or Parquet (polars)."""
    import polars as pl

    df = pl.DataFrame(list(rows)) if rows else pl.DataFrame()
    if output is not None:
        check_parent(output, "-o")
    if fmt == "csv":
        if output is None:
            sys.stdout.write(df.write_csv())
        else:
            df.write_csv(output)
    elif fmt == "parquet":
        if output is None:
            raise BBSError("--format parquet needs -o FILE")
        df.write_parquet(output)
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
