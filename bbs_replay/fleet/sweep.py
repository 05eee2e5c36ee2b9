"""A sweep's folder: the Parquet dataset of its runs, resumed and kept across interrupts.

Layout of ``OUT/``::

    sweep.json               the last grid run into this folder (for people; not read back)
    runs/part-00000001.parquet ...  the dataset: one row per run (``docs/sweeps.md``)
    logs/*.mcap              each run's log, with --keep-logs

Rows are written in parts as they finish (every ``flush_rows`` rows or ``flush_s`` seconds,
and on Ctrl-C), each part complete before it gets its name; at the end of a sweep the parts
are merged into one. A run whose ``run_id`` already has a row without an error is not run
again; a newer row of a run replaces an older one.
"""

from __future__ import annotations

import json
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from ..errors import BBSError
from .execute import Executor, Outcome, run_all
from .grid import Grid, RunSpec
from .summary import summarize
from .worker import error_row, execute_run

RUNS_DIR = "runs"
LOGS_DIR = "logs"
_PART_RE = re.compile(r"\Apart-(\d{8})\.parquet\Z")


def _parts(out_dir: Path) -> list[tuple[int, Path]]:
    d = out_dir / RUNS_DIR
    if not d.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in d.iterdir() if (m := _PART_RE.match(p.name))]
    return sorted(found)


def read_rows(out_dir: Path | str) -> pl.DataFrame:
    """Every run row in ``out_dir``, the newest row per ``run_id``."""
    parts = _parts(Path(out_dir))
    if not parts:
        return pl.DataFrame()
    try:
        frames = [pl.read_parquet(p) for _, p in parts]
    except (OSError, pl.exceptions.PolarsError) as err:
        raise BBSError(f"{out_dir}: cannot read the sweep's runs: {err}") from err
    df = pl.concat(frames, how="diagonal_relaxed")
    return df.unique(subset="run_id", keep="last", maintain_order=True)


def _write_part(out_dir: Path, rows: Sequence[dict[str, Any]], number: int) -> Path:
    d = out_dir / RUNS_DIR
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"part-{number:08d}.parquet"
    tmp = d / f".{path.name}.tmp"
    pl.DataFrame(list(rows), infer_schema_length=None).write_parquet(tmp)
    os.replace(tmp, path)
    return path


class RowWriter:
    """Buffers finished rows and writes them as numbered parts."""

    def __init__(self, out_dir: Path, flush_rows: int = 256, flush_s: float = 5.0) -> None:
        self.out_dir = out_dir
        self.flush_rows = flush_rows
        self.flush_s = flush_s
        self.buffer: list[dict[str, Any]] = []
        self.last = time.monotonic()
        parts = _parts(out_dir)
        self.next_number = parts[-1][0] + 1 if parts else 1

    def add(self, row: dict[str, Any]) -> None:
        self.buffer.append(row)
        if len(self.buffer) >= self.flush_rows or time.monotonic() - self.last >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self.buffer:
            _write_part(self.out_dir, self.buffer, self.next_number)
            self.next_number += 1
            self.buffer = []
        self.last = time.monotonic()

    def compact(self) -> None:
        """Merge every part into one (the newest row per run), then drop the old parts."""
        self.flush()
        old = _parts(self.out_dir)
        if len(old) < 2:
            return
        df = read_rows(self.out_dir)
        _write_part(self.out_dir, df.to_dicts(), self.next_number)
        self.next_number += 1
        for _, p in old:
            p.unlink()


@dataclass
class SweepResult:
    """What a sweep did. ``rows`` are the grid's runs in grid order (those done so far)."""

    grid: Grid
    out_dir: Path
    rows: list[dict[str, Any]]
    total: int
    skipped: int
    ran: int
    errors: int
    interrupted: bool
    wall_s: float
    executor: str
    summary: list[dict[str, Any]] = field(default_factory=list)


def _done_ids(out_dir: Path, runs: Sequence[RunSpec]) -> dict[str, dict[str, Any]]:
    df = read_rows(out_dir)
    if not df.height or "run_id" not in df.columns:
        return {}
    wanted = {r.run_id for r in runs}
    return {
        r["run_id"]: r
        for r in df.filter(pl.col("run_id").is_in(list(wanted))).to_dicts()
        if r.get("error") is None
    }


def run_sweep(
    grid: Grid,
    out_dir: Path | str,
    executor: Executor,
    *,
    keep_logs: bool = False,
    influence: bool = True,
    runner: Callable[[RunSpec], dict[str, Any]] = execute_run,
    on_start: Callable[[int, int], None] | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    flush_rows: int = 256,
) -> SweepResult:
    """Run the grid's missing runs on ``executor``, writing rows to ``out_dir`` as they end.

    ``on_start(to_run, already_done)`` is called once before the runs, ``on_row(row)`` after
    each. On Ctrl-C the finished rows are written and the result says ``interrupted``.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log_dir = str(out / LOGS_DIR) if keep_logs else None
    runs = grid.runs(log_dir, influence=influence)
    done = _done_ids(out, runs)
    if keep_logs:  # a run kept without its log is run again
        done = {k: r for k, r in done.items() if r.get("log") and Path(r["log"]).is_file()}
    todo = [r for r in runs if r.run_id not in done]
    (out / "sweep.json").write_text(json.dumps(grid.describe(), indent=2) + "\n")
    if on_start is not None:
        on_start(len(todo), len(runs) - len(todo))
    writer = RowWriter(out, flush_rows=flush_rows)
    new: dict[str, dict[str, Any]] = {}
    errors = 0

    def on_outcome(o: Outcome) -> None:
        nonlocal errors
        spec = todo[o.index]
        if o.ok:
            row = dict(o.value) | {"attempts": o.attempts}
        else:
            row = error_row(spec, str(o.value), o.attempts, o.wall_s)
            errors += 1
        new[spec.run_id] = row
        writer.add(row)
        if on_row is not None:
            on_row(row)

    interrupted = False
    try:
        if todo:
            run_all(executor, runner, todo, on_outcome)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        writer.flush()
        executor.close(cancel=interrupted)
    if not interrupted:
        writer.compact()
    have = done | new
    rows = [have[r.run_id] | {"index": r.index} for r in runs if r.run_id in have]
    return SweepResult(
        grid=grid,
        out_dir=out,
        rows=rows,
        total=len(runs),
        skipped=len(runs) - len(todo),
        ran=len(new),
        errors=errors,
        interrupted=interrupted,
        wall_s=time.perf_counter() - t0,
        executor=executor.label,
        summary=summarize(rows),
    )
