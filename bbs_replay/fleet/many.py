"""``bbs report`` over many logs: a row per log, effector and behavior, and the fleet
aggregate per effector, behavior and policy (mean and spread of each share)."""

from __future__ import annotations

import glob
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import BBSError
from .execute import Executor, InProcess, Outcome, run_all
from .worker import ReportJob, report_log

# The per-behavior measures aggregated over the fleet (``docs/analyzers.md``).
FLEET_MEASURES = ("presence", "weight_share", "override_share", "suppressed_share",
                  "loo_mean_abs", "shapley_mean", "vote_rate_hz")  # fmt: skip
_GLOB_CHARS = set("*?[")


def find_logs(specs: Iterable[str]) -> list[str]:
    """Paths, folders (every ``.mcap`` below, recursively) and globs to a sorted list of
    distinct log files; something that names no file is an error."""
    found: set[str] = set()
    for spec in specs:
        p = Path(spec)
        if p.is_dir():
            hits = [str(x) for x in p.rglob("*.mcap") if x.is_file()]
            if not hits:
                raise BBSError(f"{spec}: no .mcap file in this folder")
        elif p.is_file():
            hits = [spec]
        elif _GLOB_CHARS & set(spec):
            hits = [x for x in glob.glob(spec, recursive=True) if Path(x).is_file()]
            if not hits:
                raise BBSError(f"{spec}: no file matches")
        else:
            raise BBSError(f"{spec}: no such file or folder")
        found.update(hits)
    return sorted(found)


def _mean_sd(xs: Sequence[float]) -> tuple[float | None, float | None]:
    if not xs:
        return None, None
    m = math.fsum(xs) / len(xs)
    if len(xs) < 2:
        return m, None
    return m, math.sqrt(math.fsum((x - m) ** 2 for x in xs) / (len(xs) - 1))


def fleet_rows(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (effector, behavior, policy), in first-seen order: how many logs, and the mean
    and sample standard deviation of each measure over them (``null`` where undefined)."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["effector"], r["behavior"], r["policy"]), []).append(r)
    out = []
    for (eff, beh, pol), g in groups.items():
        agg: dict[str, Any] = {"effector": eff, "behavior": beh, "policy": pol, "logs": len(g)}
        for k in FLEET_MEASURES:
            xs = [float(r[k]) for r in g if isinstance(r.get(k), int | float)]
            xs = [x for x in xs if math.isfinite(x)]
            agg[f"{k}_mean"], agg[f"{k}_sd"] = _mean_sd(xs)
        out.append(agg)
    return out


def report_many(
    paths: Sequence[str],
    *,
    policies: Sequence[str] = (),
    effectors: Sequence[str] = (),
    start_off_ns: int | None = None,
    end_off_ns: int | None = None,
    shapley: bool = True,
    executor: Executor | None = None,
    trust_log_policy: bool = False,
) -> dict[str, Any]:
    """The many-log report as plain data (``docs/json-outputs.md``, ``bbs report`` over
    several logs). A log that cannot be read is an entry of ``errors``, not a failure."""
    from ..policies import get_policy

    for p in policies:
        get_policy(p)  # an unknown policy fails before any work
    opts = (tuple(policies), tuple(effectors), start_off_ns, end_off_ns, shapley)
    jobs = [ReportJob(p, *opts, trust_log_policy) for p in paths]
    results: dict[int, Outcome] = {}
    run_all(executor or InProcess(), report_log, jobs, lambda o: results.__setitem__(o.index, o))
    logs: list[dict[str, Any]] = []
    rows: list[dict[str, Any]] = []
    errors: list[dict[str, str]] = []
    for i, job in enumerate(jobs):
        o = results[i]
        if not o.ok:
            errors.append({"log": job.path, "error": str(o.value)})
            continue
        res = o.value
        m = res["mission"] or {}
        logs.append({
            "log": job.path, "live_policy": res["live_policy"], "recovered": res["recovered"],
            "docked": m.get("docked"), "collisions": m.get("collisions"),
            "buoys_passed": m.get("buoys_passed"), "time_to_finish_s": m.get("time_to_finish_s"),
        })  # fmt: skip
        rows += [{"log": job.path, **r} for r in res["rows"]]
    return {
        "logs": logs,
        "rows": rows,
        "fleet": fleet_rows(rows),
        "errors": errors,
        "policies": list(policies),
    }
