"""Sweeps: a row per run, resumed without rework, the same table on a local pool, in this
process and on a real Dask LocalCluster; failures retried once, then an error row."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import polars as pl
import pytest
import sweep_support

from bbs_replay.fleet import Grid, InProcess, LocalPool, read_rows, run_sweep
from bbs_replay.fleet.worker import success
from bbs_replay.sim import load_scenario, parse_scenario, simulate

POLICIES = ["weighted", "priority_wta"]
DETERMINISTIC = ["run_id", "seed", "policy", "setting", "success", "buoys_passed", "collisions",
                 "docked", "time_to_finish_s", "min_clearance_m", "path_length_m", "votes",
                 "weight_share.turn_rate.track_buoy"]  # fmt: skip


SHORT = parse_scenario(sweep_support.short_scenario_text(), source="short.toml")


def _grid(seeds: range, duration_s: float | None = None) -> Grid:
    dur = None if duration_s is None else round(duration_s * 1e9)
    return Grid.build(SHORT, list(seeds), POLICIES, (), dur)


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """The issue's check: 8 seeds x 2 policies, whole runs (to the dock or a collision),
    on a local pool of 2."""
    out = tmp_path_factory.mktemp("sweep")
    return out, run_sweep(_grid(range(8)), out, LocalPool(2))


def test_a_sweep_of_8_seeds_by_2_policies_writes_16_rows(swept: tuple[Path, Any]) -> None:
    out, res = swept
    df = read_rows(out)
    assert df.height == 16 and res.ran == 16 and res.errors == 0
    assert df["error"].null_count() == 16
    assert sorted(zip(df["policy"], df["seed"], strict=True)) == sorted(
        (p, s) for p in POLICIES for s in range(8)
    )
    assert {"wall_s", "attempts", "presence.speed.cruise", "end_s"} <= set(df.columns)
    assert len(list((out / "runs").glob("*.parquet"))) == 1  # parts merged at the end


def test_the_success_rates_match_running_the_runs_one_by_one(swept: tuple[Path, Any]) -> None:
    _, res = swept
    for row in res.summary:
        wins = sum(success(simulate(SHORT, seed=s, policy=row["policy"]).mission) for s in range(8))
        assert row["runs"] == 8 and row["successes"] == wins
        assert row["success_rate"] == wins / 8
        assert 0.0 <= row["success_lo"] <= row["success_rate"] <= row["success_hi"] <= 1.0
    assert 0 < sum(r["successes"] for r in res.summary) < 16  # the grid tells runs apart


def test_a_second_run_does_no_work_and_gives_the_same_table(swept: tuple[Path, Any]) -> None:
    out, res = swept

    def boom(spec: Any) -> dict[str, Any]:
        raise AssertionError("a finished run was run again")

    again = run_sweep(_grid(range(8)), out, InProcess(), runner=boom)
    assert again.ran == 0 and again.skipped == 16
    assert again.summary == res.summary


def test_a_dask_local_cluster_gives_the_same_table(swept: tuple[Path, Any], tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    from bbs_replay.fleet import DaskPool

    _, res = swept
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
    ) as cluster:
        on_dask = run_sweep(_grid(range(8)), tmp_path, DaskPool(cluster.scheduler_address))
    assert on_dask.ran == 16 and on_dask.errors == 0
    assert on_dask.summary == res.summary
    a = pl.DataFrame(res.rows).select(DETERMINISTIC)
    b = pl.DataFrame(on_dask.rows).select(DETERMINISTIC)
    assert a.equals(b)


def test_interrupting_keeps_the_finished_rows_and_a_rerun_does_the_rest(tmp_path: Path) -> None:
    grid = _grid(range(4), duration_s=3.0)
    seen: list[str] = []

    def stop_after_three(row: dict[str, Any]) -> None:
        seen.append(row["run_id"])
        if len(seen) == 3:
            raise KeyboardInterrupt

    res = run_sweep(grid, tmp_path, InProcess(), on_row=stop_after_three)
    assert res.interrupted and read_rows(tmp_path).height == 3
    rest = run_sweep(grid, tmp_path, InProcess())
    assert not rest.interrupted and rest.ran == 5 and rest.skipped == 3
    assert read_rows(tmp_path).height == 8
    whole = run_sweep(grid, tmp_path / "whole", InProcess())
    assert rest.summary == whole.summary


def test_a_failing_run_is_retried_once_then_becomes_an_error_row(tmp_path: Path) -> None:
    sweep_support.CALLS.clear()
    grid = Grid.build(load_scenario("default"), [0, 1, 2], ["weighted"], (), round(2e9))
    res = run_sweep(grid, tmp_path, InProcess(), runner=sweep_support.flaky)
    rows = {r["seed"]: r for r in res.rows}
    assert sweep_support.CALLS == {0: 1, 1: 2, 2: 2}
    assert rows[0]["error"] is None and rows[0]["attempts"] == 1
    assert rows[2]["error"] is None and rows[2]["attempts"] == 2
    assert rows[1]["error"] == "RuntimeError: boom on seed 1" and rows[1]["attempts"] == 2
    assert res.errors == 1 and res.summary[0]["errors"] == 1 and res.summary[0]["runs"] == 3
    # the error row is run again by the next sweep; the good ones are not
    sweep_support.CALLS.clear()
    run_sweep(grid, tmp_path, InProcess(), runner=sweep_support.flaky)
    assert sweep_support.CALLS == {1: 2}


def test_a_task_submitted_once_a_worker_died_goes_to_a_new_pool() -> None:
    # the race behind a flaky sweep: the pool broke, and the next submit came before any of
    # its tasks was collected (submit raised BrokenProcessPool out of the sweep)
    import time

    pool = LocalPool(1)
    try:
        dead = pool.submit(sweep_support.die, None)
        deadline = time.monotonic() + 60
        while not getattr(pool._pool, "_broken", False):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        fresh = pool.submit(sweep_support.same, 5)
        assert pool.wait([fresh]) == [fresh] and pool.result(fresh) == (True, 5)
        ok, why = pool.result(dead)
        assert not ok and "worker died" in why
    finally:
        pool.close()


def test_a_worker_that_dies_is_retried_and_never_stops_the_sweep(tmp_path: Path) -> None:
    grid = Grid.build(load_scenario("default"), [0, 1, 2, 3], ["weighted"], (), round(2e9))
    res = run_sweep(grid, tmp_path, LocalPool(2), runner=sweep_support.dies_on_seed_1)
    rows = {r["seed"]: r for r in res.rows}
    assert set(rows) == {0, 1, 2, 3}
    assert "worker died" in rows[1]["error"] and rows[1]["attempts"] == 2
    assert all(rows[s]["error"] is None for s in (0, 2, 3))


def test_kept_logs_hold_each_run(tmp_path: Path) -> None:
    from recorders.reader import load

    grid = Grid.build(load_scenario("default"), [0, 1], ["weighted"], (), round(5e9))
    res = run_sweep(grid, tmp_path, InProcess(), keep_logs=True)
    for row in res.rows:
        log = load(row["log"])
        assert log.config.seed == row["seed"] and log.config.policy == row["policy"]
        assert log.mission is not None and log.mission["path_length_m"] == row["path_length_m"]
    assert not list(tmp_path.rglob("*.part"))


def test_a_run_too_short_for_one_tick_is_a_row_without_influence(tmp_path: Path) -> None:
    grid = Grid.build(SHORT, [0], ["weighted"], (), 1_000_000)
    (row,) = run_sweep(grid, tmp_path, InProcess()).rows
    assert row["error"] is None and row["outputs"] == 0 and row["cpu_s"] >= 0
    assert not any(k.startswith("weight_share.") for k in row)
