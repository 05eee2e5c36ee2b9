"""``bbs cat LOG``: the records themselves, as a table or JSON lines (as ``mcap cat``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from ..logcut import cut, iter_records, log_topics
from ..runlog import RunLog
from . import main
from .output import check_parent, format_option, is_stdout, json_text, output_option
from .params import build_selection, selection_options

_BATCH = 4096  # lines written at once


def _g(x: Any) -> str:
    return f"{x:.6g}" if isinstance(x, float) else str(x)


def summary(rec: dict[str, Any]) -> str:
    """One record in a few words (the text table's last column)."""
    kind = rec["type"]
    if kind == "vote":
        return (f"value={_g(rec['value'])} priority={_g(rec['priority'])} "
                f"lifetime={rec['lifetime_ns'] / 1e9:g}s seq={rec['seq']} "
                f"cast={rec['cast_ns'] / 1e9:.4f}")  # fmt: skip
    if kind == "output":
        text = f"value={_g(rec['value'])} {rec['mode']} n_live={rec['n_live']}"
        if rec["winner"]:
            text += f" winner={rec['winner']}"
        return text + (" clamped" if rec["clamped"] else "")
    if kind == "event":
        return f"{rec['kind']} {rec['component']}" + (f": {rec['detail']}" if rec["detail"] else "")
    data = dict(rec["data"])
    if kind == "world":
        movers = data.pop("movers", [])
        data["movers"] = len(movers)
    text = " ".join(
        f"{k}={_g(v) if not isinstance(v, list) else '[' + str(len(v)) + ']'}"
        for k, v in data.items()
    )
    return text if len(text) <= 120 else text[:117] + "..."


def lines(log: RunLog, records: Iterator[dict[str, Any]], fmt: str) -> Iterator[str]:
    t0 = log.start_ns
    if fmt == "jsonl":
        for rec in records:
            yield json_text(rec, indent=None)
        return
    width = max((len(t) for t in log_topics(log)), default=5)
    yield f"{'t_s':>12}  {'topic':<{width}}  record"
    for rec in records:
        yield f"{(rec['t_ns'] - t0) / 1e9:>12.6f}  {rec['topic']:<{width}}  {summary(rec)}"


@main.command("cat")
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(path_type=Path))
@selection_options
@format_option(("text", "jsonl", "json"))
@output_option()
def cat_cmd(
    log_path: Path,
    start: int | None,
    end: int | None,
    behaviors: tuple[str, ...],
    effectors: tuple[str, ...],
    topics: tuple[str, ...],
    fmt: str,
    output: Path | None,
) -> None:
    """Print the records of LOG.mcap in time order: votes, effector outputs, events, sensor
    readings and world states, as a table, JSON lines (jsonl) or one JSON document.

    The selection options are those of bbs filter: bbs cat shows what bbs filter keeps
    (without the votes it carries in from before the window).
    """
    from recorders.reader import load

    if output is not None:
        check_parent(output, "-o")
    log = load(log_path)
    sel = build_selection(log, start, end, behaviors, effectors, topics)
    part = cut(log, sel, carry=False).log
    if log.recovered:
        click.echo(f"warning: {log_path}: {log.recovery_note}", err=True)
    if fmt == "json":
        from .output import dump_json

        dump_json({"log": str(log_path), "start_ns": log.start_ns,
                   "records": list(iter_records(part))}, output)  # fmt: skip
        return
    out = None if output is None or is_stdout(output) else open(output, "w")  # noqa: SIM115
    try:
        batch: list[str] = []
        for line in lines(part, iter_records(part), fmt):
            batch.append(line)
            if len(batch) >= _BATCH:
                _write(batch, out)
                batch = []
        _write(batch, out)
    finally:
        if out is not None:
            out.close()


def _write(batch: list[str], out: Any) -> None:
    if not batch:
        return
    text = "\n".join(batch) + "\n"
    if out is None:
        click.echo(text, nl=False)
    else:
        out.write(text)
