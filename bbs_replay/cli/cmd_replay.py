"""``bbs replay``: re-fuse a log's votes under other policies and what-if changes."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import click
import polars as pl

from ..errors import BBSError
from ..fusion import get_policy
from ..replay import OPEN_LOOP_NOTE, WhatIf, compare, prepare, replay_log, series
from ..timeutil import to_seconds
from . import main
from .output import check_parent, dump_json, format_option, output_option, text_table, write_table
from .params import parse_assignments, parse_duration_ns, parse_float


def build_what_if(
    drop: tuple[str, ...],
    set_priority: tuple[str, ...],
    scale_priority: tuple[str, ...],
    scale_lifetime: tuple[str, ...],
    add_latency: tuple[str, ...],
    p_max: float | None,
    supersede: bool | None,
) -> WhatIf:
    sp = parse_assignments(set_priority, what="--set-priority")
    kp = parse_assignments(scale_priority, what="--scale-priority")
    sl = parse_assignments(scale_lifetime, what="--scale-lifetime", allow_bare=True)
    al = parse_assignments(add_latency, what="--add-latency", allow_bare=True)
    return WhatIf(
        drop=drop,
        set_priority={b: parse_float(x, what=f"--set-priority {b}") for b, x in sp.items()},
        scale_priority={b: parse_float(x, what=f"--scale-priority {b}") for b, x in kp.items()},
        scale_lifetime={
            b: parse_float(x, what=_named("--scale-lifetime", b)) for b, x in sl.items()
        },
        add_latency_ns={
            b: parse_duration_ns(x, what=_named("--add-latency", b), default_unit="ms")
            for b, x in al.items()
        },
        p_max=p_max,
        supersede=supersede,
    )


def _named(option: str, behavior: str) -> str:
    return option if behavior == "*" else f"{option} {behavior}"


def run_replay(
    log: Any, policies: list[str], what_if: WhatIf, effectors: list[str] | None, engine: Any
) -> tuple[list[dict[str, Any]], list[pl.DataFrame]]:
    """Compare rows and per-tick series, one per (effector, policy)."""
    rows: list[dict[str, Any]] = []
    frames: list[pl.DataFrame] = []
    outputs = {k[0]: df for k, df in log.outputs.partition_by("effector", as_dict=True).items()}
    # resolve first: a bad policy fails before any work; rows carry each policy's own name
    resolved = list({p.name: p for p in map(get_policy, policies)}.values())
    order = {p.name: i for i, p in enumerate(resolved)}
    prepared = prepare(log, what_if, effectors)
    for pol in resolved:
        replayed = replay_log(log, pol, engine=engine, prepared=prepared)
        for eff, rep in replayed.items():
            live = outputs.get(eff, log.outputs.clear())
            rows.append(compare(live, rep))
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
@click.option("--drop", multiple=True, metavar="B", help="What-if: drop behavior B's votes.")
@click.option(
    "--set-priority", multiple=True, metavar="B=P", help="What-if: every vote of B gets priority P."
)
@click.option(
    "--scale-priority",
    multiple=True,
    metavar="B=F",
    help="What-if: multiply B's priorities by F (saturating at p_max).",
)
@click.option(
    "--scale-lifetime",
    multiple=True,
    metavar="[B=]F",
    help="What-if: multiply lifetimes by F (of B, or of all).",
)
@click.option(
    "--add-latency",
    multiple=True,
    metavar="[B=]DUR",
    help="What-if: delay arrivals by DUR, e.g. 50ms (of B, or of all).",
)
@click.option("--p-max", type=float, default=None, help="What-if: another maximum priority.")
@click.option(
    "--supersede/--no-supersede",
    default=None,
    help="What-if: one vote slot per behavior on or off.",
)
@click.option(
    "--series",
    "series_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the per-tick series (.csv or .parquet).",
)
@click.option(
    "--engine",
    type=click.Choice(["auto", "generic", "batch"]),
    default="auto",
    show_default=True,
    help="Fusion engine (both give the same bits).",
)
@format_option()
@output_option()
def replay_cmd(
    log_path: Path,
    policies: tuple[str, ...],
    effectors: tuple[str, ...],
    drop: tuple[str, ...],
    set_priority: tuple[str, ...],
    scale_priority: tuple[str, ...],
    scale_lifetime: tuple[str, ...],
    add_latency: tuple[str, ...],
    p_max: float | None,
    supersede: bool | None,
    series_path: Path | None,
    engine: str,
    fmt: str,
    output: Path | None,
) -> None:
    """Re-fuse the votes of LOG.mcap under other policies and compare with the live outputs.

    Replay is open-loop: the logged votes were cast while the robot followed the live
    outputs.
    """
    from recorders.reader import load

    what_if = build_what_if(drop, set_priority, scale_priority, scale_lifetime, add_latency,
                            p_max, supersede)  # fmt: skip
    log = load(log_path)
    pols = list(dict.fromkeys(policies)) or [log.config.policy]
    rows, frames = run_replay(log, pols, what_if, list(effectors) or None, engine)
    if series_path is not None:
        _write_series(pl.concat(frames, how="vertical") if frames else pl.DataFrame(),
                      series_path)  # fmt: skip
    if log.recovered:
        click.echo(f"warning: {log_path}: {log.recovery_note}", err=True)
    for r in rows:
        if r["errors"]:
            click.echo(
                f"warning: policy {r['policy']!r} failed on {r['errors']} tick(s) of "
                f"{r['effector']!r} (held idle there): {r['first_error']}",
                err=True,
            )
    if fmt == "json":
        dump_json({
            "log": str(log_path),
            "live_policy": log.config.policy,
            "open_loop": True,
            "note": OPEN_LOOP_NOTE,
            "what_if": what_if.describe(),
            "recovered": log.recovered,
            "rows": rows,
        }, output)  # fmt: skip
    elif fmt == "text":
        click.echo(render_text(str(log_path), log.config.policy, what_if, rows), nl=False)
    else:
        flat = []
        for r in rows:
            base = {k: v for k, v in r.items() if k not in ("modes", "live_modes")}
            base |= {f"mode_{k}": v for k, v in r["modes"].items()}
            flat.append(base)
        write_table(flat, fmt, output)


def _write_series(df: pl.DataFrame, path: Path) -> None:
    check_parent(path, "--series")
    if path.suffix == ".parquet":
        df.write_parquet(path)
    elif path.suffix == ".csv":
        df.write_csv(path)
    else:
        raise BBSError(f"--series {path}: the file name must end in .csv or .parquet")


def render_text(path: str, live_policy: str, what_if: WhatIf, rows: list[dict[str, Any]]) -> str:
    lines = [f"replay of {path} (live policy: {live_policy})"]
    if not what_if.is_empty():
        lines.append("what-if: " + "; ".join(what_if.describe()))
    lines += ["", replay_table(rows), ""]
    lines += textwrap.wrap("note: " + OPEN_LOOP_NOTE + ".", 100)
    return "\n".join(lines) + "\n"


def replay_table(rows: list[dict[str, Any]]) -> str:
    """The comparison rows as a text table (under 100 columns)."""
    table = []
    for r in rows:
        first = r["first_divergence_ns"]
        m = r["modes"]
        table.append([
            r["effector"], r["policy"], str(r["ticks"]), f"{r['max_abs_diff']:.3f}",
            f"{r['mean_abs_diff']:.3f}", f"{r['rms_diff']:.3f}",
            f"{100 * r['frac_changed']:.1f}%",
            "-" if first is None else f"{to_seconds(first):.2f}",
            f"{m['FUSED']}/{m['OVERRIDE']}/{m['FALLBACK']}/{m['IDLE']}",
        ])  # fmt: skip
    header = ["effector", "policy", "ticks", "max|d|", "mean|d|", "rms", "changed",
              "diverges s", "modes F/O/B/I"]  # fmt: skip
    return text_table(table, header)
