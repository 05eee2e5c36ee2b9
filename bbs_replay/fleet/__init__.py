"""Fleet scale: closed-loop re-simulation, sweeps of runs and reports over many logs, in
this process, on a local process pool or on a Dask cluster (``docs/sweeps.md``).

    from bbs_replay.fleet import Grid, LocalPool, parse_seeds, run_sweep
    from bbs_replay.sim import load_scenario
    grid = Grid.build(load_scenario("default"), parse_seeds("0-7"), ["weighted", "priority_wta"])
    result = run_sweep(grid, "sweep/", LocalPool(2))
    result.summary   # one row per policy and setting: success rate with a Wilson interval, ...
"""

from .execute import DaskPool, Executor, InProcess, LocalPool, make_executor, run_all
from .grid import Grid, RunSpec, apply_setting, parse_seeds, parse_settings
from .many import find_logs, fleet_rows, report_many
from .resim import Resimulated, apply_what_if, resimulate, resimulate_log, scenario_of
from .summary import summarize, wilson
from .sweep import SweepResult, read_rows, run_sweep

__all__ = [
    "DaskPool",
    "Executor",
    "Grid",
    "InProcess",
    "LocalPool",
    "Resimulated",
    "RunSpec",
    "SweepResult",
    "apply_setting",
    "apply_what_if",
    "find_logs",
    "fleet_rows",
    "make_executor",
    "parse_seeds",
    "parse_settings",
    "read_rows",
    "report_many",
    "resimulate",
    "resimulate_log",
    "run_all",
    "run_sweep",
    "scenario_of",
    "summarize",
    "wilson",
]
