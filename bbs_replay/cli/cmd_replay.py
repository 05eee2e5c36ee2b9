"""``bbs replay``: re-fuse a log's votes under other policies and what-if changes."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import click
import polars as pl

from ..errors import BBSError
from ..policies import Policy, get_policy, logged_policy
from ..replay import ENGINES, OPEN_LOOP_NOTE, WhatIf, compare, prepare, replay_log, series
from ..runlog import RunLog
from ..timeutil import to_seconds
from . import main
from .output import (
    check_parent,
    dump_json,
    format_option,
    output_option,
    text_table,
    warn,
    warn_log,
    write_frame,
    write_table,
)
from .params import (
    build_what_if,
    parse_ticks,
    resolve_window,
    ticks_label,
    ticks_option,
    trust_option,
    what_if_options,
    window_options,
)


def run_replay(
    log: RunLog,
    policies: list[Policy],
    what_if: WhatIf,
    effectors: list[str] | None,
    engine: Any,
    window: tuple[int | None, int | None] = (None, None),
    ticks: str | int = "logged",
) -> tuple[list[dict[str, Any]], list[pl.DataFrame]]:
    """Compare rows and per-tick series, one per (effector, policy). With a ``window``
    (absolute log times ``[start, end)``) the whole log is re-fused, so that everything
    before the window counts as it did, and only the window's ticks are compared."""
    start, end = window
    rows: list[dict[str, Any]] = []
    frames: list[pl.DataFrame] = []
    live_outputs = log.outputs
    if start is not None:
        live_outputs = live_outputs.filter(pl.col("t_ns") >= start)
    if end is not None:
        live_outputs = live_outputs.filter(pl.col("t_ns") < end)
    outputs = {k[0]: df for k, df in live_outputs.partition_by("effector", as_dict=True).items()}
    # rows carry each policy's own name
    resolved = list({p.name: p for p in policies}.values())
    order = {p.name: i for i, p in enumerate(resolved)}
    prepared = prepare(log, what_if, effectors, ticks=ticks)
    for pol in resolved:
        replayed = replay_log(log, pol, engine=engine, prepared=prepared)
        for eff, full in replayed.items():
            rep = full if window == (None, None) else full.window(start, end)
            live = outputs.get(eff, log.outputs.clear())
            rows.append(compare(live, rep, ticks_from=ticks_label(ticks),
                                event_driven=prepared.specs[eff].event_driven))  # fmt: skip
            frames.append(series(live, rep))
    rows.sort(key=lambda r: (r["effector"], order[r["policy"]]))
    return rows, frames


@main.command("replay")
@click.argument("log_path", metavar="LOG.mcap", type=click.Path(path_type=Path))
@click.option(
    "--policy",
    "policies",
    multiple=True,
    metavar="P",
    help="Policy to re-fuse with (repeatable; name or module:function). "
    "Default: the log's live policy.",
)
@click.option(
    "--effector", "effectors", multiple=True, metavar="E", help="Only these effectors (repeatable)."
)
@window_options
@what_if_options
@trust_option
@ticks_option
@click.option(
    "--series",
    "series_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the per-tick series (.csv or .parquet).",
)
@click.option(
    "--engine",
    type=click.Choice(list(ENGINES)),
    default="auto",
    show_default=True,
    help="Fusion engine: batch (compiled), generic (per-tick policy), live (the live loop); "
    "all give the same bits.",
)
@format_option()
@output_option()
def replay_cmd(
    log_path: Path,
    policies: tuple[str, ...],
    effectors: tuple[str, ...],
    start: int | None,
    end: int | None,
    series_path: Path | None,
    engine: str,
    fmt: str,
    output: Path | None,
    trust_log_policy: bool,
    ticks: str,
    **what_if_opts: Any,
) -> None:
    """Re-fuse the votes of LOG.mcap under other policies and compare with the live outputs.

    Replay is open-loop: the logged votes were cast while the robot followed the live
    outputs.
    """
    from recorders.reader import load

    what_if = build_what_if(**what_if_opts)
    tick_choice = parse_ticks(ticks)
    log = load(log_path)
    # the user's names may be module:function; the log's own name is data (design §5)
    pols = ([get_policy(p) for p in dict.fromkeys(policies)] if policies
            else [logged_policy(log.config.policy, trust=trust_log_policy)])  # fmt: skip
    window = resolve_window(log, start, end)
    rows, frames = run_replay(log, pols, what_if, list(effectors) or None, engine, window,
                              tick_choice)  # fmt: skip
    if series_path is not None:
        _write_series(pl.concat(frames, how="vertical") if frames else pl.DataFrame(),
                      series_path)  # fmt: skip
    warn_log(log_path, log)
    if not rows:
        warn(f"{log_path}: no effector to replay: nothing to compare")
    for r in rows:
        if not r["ticks"]:
            warn(f"{log_path}: effector {r['effector']!r} has no live outputs in the log: "
                 "nothing to compare (its row has no differences, not zero ones)")  # fmt: skip
        if r["errors"]:
            warn(
                f"policy {r['policy']!r} failed on {r['errors']} tick(s) of "
                f"{r['effector']!r} (held idle there): {r['first_error']}"
            )
    if fmt == "json":
        dump_json({
            "log": str(log_path),
            "live_policy": log.config.policy,
            "open_loop": True,
            "note": OPEN_LOOP_NOTE,
            "what_if": what_if.describe(),
            "ticks": ticks_label(tick_choice),
            "recovered": log.recovered,
            "window": None if window == (None, None) else {
                "start_ns": window[0], "end_ns": window[1]},
            "rows": rows,
        }, output)  # fmt: skip
    elif fmt == "text":
        click.echo(render_text(str(log_path), log.config.policy, what_if, rows, window,
                               ticks_label(tick_choice), int(log.start_ns)), nl=False)  # fmt: skip
    else:
        flat = []
        for r in rows:
            base = {k: v for k, v in r.items() if k not in ("modes", "live_modes")}
            base |= {f"mode_{k}": v for k, v in r["modes"].items()}
            flat.append(base)
        write_table(flat, fmt, output)


def _write_series(df: pl.DataFrame, path: Path) -> None:
    check_parent(path, "--series")
    if path.suffix in (".parquet", ".csv"):
        write_frame(df, path.suffix[1:], path)
    else:
        raise BBSError(f"--series {path}: the file name must end in .csv or .parquet")


def render_text(
    path: str,
    live_policy: str,
    what_if: WhatIf,
    rows: list[dict[str, Any]],
    window: tuple[int | None, int | None] = (None, None),
    ticks: str = "logged",
    t0: int = 0,
) -> str:
    """The text report; times are seconds from ``t0``, the log's start (what ``--start`` and
    ``--end`` take), so that a wall-clock log does not print Unix times."""
    lines = [f"replay of {path} (live policy: {live_policy})"]
    if window != (None, None):
        a, b = window
        lines.append(
            f"window: [{'start' if a is None else f'{to_seconds(a - t0):g} s'}, "
            f"{'end' if b is None else f'{to_seconds(b - t0):g} s'}) from the log's start; "
            "the whole log is re-fused, the window's ticks compared"
        )
    if not what_if.is_empty():
        lines.append("what-if: " + "; ".join(what_if.describe()))
    if ticks != "logged":
        lines += [f"ticks: {ticks} (not the logged ones: no per-tick comparison with live)",
                  "", unaligned_table(rows), ""]  # fmt: skip
        lines += textwrap.wrap("note: " + OPEN_LOOP_NOTE + ".", 100)
        return "\n".join(lines) + "\n"
    lines += ["", replay_table(rows, t0), ""]
    lines += textwrap.wrap("note: " + OPEN_LOOP_NOTE + ".", 100)
    return "\n".join(lines) + "\n"


def unaligned_table(rows: list[dict[str, Any]]) -> str:
    """Rows replayed at other ticks than the logged ones: counts, and whether the outputs
    are the live ones."""
    table = []
    for r in rows:
        m = r["modes"]
        same = r["matches_live"]
        table.append([
            r["effector"], r["policy"], str(r["ticks"]), str(r["published"]),
            str(sum(r["live_modes"].values())),
            "-" if same is None else ("yes" if same else "no"),
            f"{m['FUSED']}/{m['OVERRIDE']}/{m['FALLBACK']}/{m['IDLE']}",
        ])  # fmt: skip
    header = ["effector", "policy", "ticks", "outputs", "live outputs", "same as live",
              "modes F/O/B/I"]  # fmt: skip
    return text_table(table, header)


def replay_table(rows: list[dict[str, Any]], t0: int = 0) -> str:
    """The comparison rows as a text table (under 100 columns); the first divergence in
    seconds from ``t0``, the log's start."""
    table = []
    for r in rows:
        first = r["first_divergence_ns"]
        m = r["modes"]
        if not r["ticks"]:
            table.append([r["effector"], r["policy"], "0", "-", "-", "-", "-", "-",
                          "nothing to compare"])  # fmt: skip
            continue
        table.append([
            r["effector"], r["policy"], str(r["ticks"]), f"{r['max_abs_diff']:.3f}",
            f"{r['mean_abs_diff']:.3f}", f"{r['rms_diff']:.3f}",
            f"{100 * r['frac_changed']:.1f}%",
            "-" if first is None else f"{to_seconds(first - t0):.2f}",
            f"{m['FUSED']}/{m['OVERRIDE']}/{m['FALLBACK']}/{m['IDLE']}",
        ])  # fmt: skip
    header = ["effector", "policy", "ticks", "max|d|", "mean|d|", "rms", "changed",
              "diverges s", "modes F/O/B/I"]  # fmt: skip
    return text_table(table, header)
