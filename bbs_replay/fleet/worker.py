"""What a worker runs: one closed-loop run of a sweep, or one log's report, to one row.

Everything here is a plain function of plain data, so that it pickles to a local process
pool and to a Dask worker alike.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._version import __version__
from ..errors import ConfigError
from ..sinks import MemorySink, Sink
from .grid import RunSpec

# The influence measures a sweep row keeps per effector and behavior (``docs/analyzers.md``).
INFLUENCE_KEYS = ("presence", "weight_share", "override_share")


def success(mission: Mapping[str, Any]) -> bool:
    """A run succeeds when the boat passed every buoy, never collided and docked."""
    return bool(
        mission.get("docked")
        and mission.get("collisions", 1) == 0
        and mission.get("buoys_passed") == mission.get("buoys_total")
    )


def influence_columns(log: Any) -> dict[str, float | None]:
    """``{"weight_share.turn_rate.track_buoy": 0.41, ...}`` under the live policy."""
    from analyzers.report import build_report

    if not log.outputs.height:  # a run too short for one effector tick has no influence
        return {}
    # the run's policy is the one the sweep's user named, not a name read from a file
    rep = build_report(log, shapley=False, with_seed_claim=False, trust_log_policy=True)
    out: dict[str, float | None] = {}
    for r in rep["rows"]:
        for k in INFLUENCE_KEYS:
            out[f"{k}.{r['effector']}.{r['behavior']}"] = r[k]
    return out


def base_row(spec: RunSpec) -> dict[str, Any]:
    """The columns that name a run, the same in its result row and in its error row."""
    row: dict[str, Any] = {
        "run_id": spec.run_id,
        "index": spec.index,
        "scenario": spec.scenario_name,
        "seed": spec.seed,
        "policy": spec.policy,
        "setting": spec.setting_label,
    }
    for key, value in spec.setting:
        row[f"set.{key}"] = value
    row["package_version"] = spec.package_version
    return row


def execute_run(spec: RunSpec) -> dict[str, Any]:
    """Run ``spec`` closed-loop and return its row; raises on failure (the caller retries
    once and then records an error row)."""
    from recorders.recorder import McapRecorder

    from ..runlog import from_memory
    from ..sim import build, parse_scenario

    t0, c0 = time.perf_counter(), time.process_time()
    if spec.package_version != __version__:
        raise ConfigError(
            f"this worker has bbs-replay {__version__}, the sweep needs {spec.package_version}"
        )
    scenario = parse_scenario(spec.scenario_text, source=spec.scenario_source)
    setup = build(scenario, seed=spec.seed, policy=spec.policy)
    memory = MemorySink() if spec.influence else None
    sinks: list[Sink] = [memory] if memory is not None else []
    part = None
    if spec.log_path is not None:
        # written beside its final name, renamed when whole: a killed run leaves no log
        part = Path(spec.log_path + ".part")
        part.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(McapRecorder(part, geometry=setup.world.geometry()))
    summary = setup.run(spec.duration_ns, sinks)
    if part is not None:
        os.replace(part, spec.log_path)  # type: ignore[arg-type]
    mission = dict(summary.mission)
    row = base_row(spec)
    row |= {"success": success(mission), **mission}
    row |= {
        "end_s": summary.end_ns / 1e9,
        "votes": summary.votes,
        "outputs": summary.outputs,
        "refused_votes": sum(summary.refused.values()),
        "faults": sum(summary.faults.values()),
    }
    if memory is not None:
        row |= influence_columns(from_memory(memory))
    row |= {
        "log": spec.log_path,
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "attempts": 1,
        "error": None,
    }
    return row


def error_row(spec: RunSpec, error: str, attempts: int, wall_s: float) -> dict[str, Any]:
    return base_row(spec) | {"wall_s": wall_s, "attempts": attempts, "error": error}


# --------------------------------------------------------------------------- many logs


@dataclass(frozen=True, slots=True)
class ReportJob:
    """One log of a many-log report, with the options of ``bbs report``; the window is in
    ns from each log's own start."""

    path: str
    policies: tuple[str, ...] = ()
    effectors: tuple[str, ...] = ()
    start_off_ns: int | None = None
    end_off_ns: int | None = None
    shapley: bool = True
    trust_log_policy: bool = False


def report_log(job: ReportJob) -> dict[str, Any]:
    """The influence rows and the mission of one log (``bbs report``'s own library call)."""
    from analyzers.report import build_report
    from recorders.reader import load

    log = load(job.path)
    t0 = int(log.start_ns)
    rep = build_report(
        log,
        policies=list(job.policies),
        start_ns=None if job.start_off_ns is None else t0 + job.start_off_ns,
        end_ns=None if job.end_off_ns is None else t0 + job.end_off_ns,
        effectors=list(job.effectors) or None,
        shapley=job.shapley,
        with_seed_claim=False,
        trust_log_policy=job.trust_log_policy,
    )
    return {
        "log": job.path,
        "live_policy": rep["live_policy"],
        "rows": rep["rows"],
        "mission": rep["mission"],
        "recovered": rep["recovered"],
        "recovery_note": log.recovery_note if log.recovered else "",
        "notes": rep["notes"],
    }
