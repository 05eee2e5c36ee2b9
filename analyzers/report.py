"""The whole influence report of a log: what ``bbs report`` prints (``docs/analyzers.md``).

from analyzers.report import build_report
rep = build_report(log, policies=["priority_wta"], start_ns=0, end_ns=60 * 10**9)
rep["rows"], rep["effectors"], rep["mission"], rep["legs"], rep["seed_claim"]

``analyze_report`` gives the same report together with the per-tick analyses it was computed
from (what the HTML page plots: :mod:`analyzers.series`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from bbs_replay.errors import PolicyError
from bbs_replay.policies import Policy, get_policy, logged_policy
from bbs_replay.replay import prepare
from bbs_replay.runlog import RunLog

from . import effector_stats as es
from .influence import (
    NS,
    EffectorInfluence,
    Window,
    analyze_effector,
    map_effectors,
    resolve_window,
    rows_for,
)
from .mission import leg_rows, legs, mission
from .seed_claim import seed_claim
from .shapley import MAX_SHAPLEY
from .ticks import slot_table


@dataclass
class ReportData:
    """A report and what it was computed from: ``report`` is :func:`build_report`'s dict;
    ``results[(effector, policy)]`` the per-tick analysis of each effector under each
    reported policy (over the whole log), ``window`` the window the report averages over."""

    report: dict[str, Any]
    results: dict[tuple[str, str], EffectorInfluence]
    window: Window


def _builtin(pol: Policy) -> bool:
    """Whether ``pol`` is one of the package's own policies, with a batch form."""
    return pol.batch is not None and pol.fuse.__module__.startswith("bbs_replay.")


def build_report(
    log: RunLog,
    *,
    policies: Sequence[str] = (),
    start_ns: int | None = None,
    end_ns: int | None = None,
    effectors: Sequence[str] | None = None,
    shapley: bool = True,
    with_seed_claim: bool = True,
    trust_log_policy: bool = False,
) -> dict[str, Any]:
    """The report as plain data (the JSON of ``bbs report``). ``start_ns``/``end_ns`` are
    absolute log times; the live policy comes first, then ``policies`` (deduplicated).

    ``policies`` are the caller's names (a ``module:function`` among them is imported); the
    live policy is the log's name, resolved among the built-in and installed policies only
    unless ``trust_log_policy``. When it cannot be resolved and ``policies`` are given, the
    report goes on without it and says so."""
    return analyze_report(
        log, policies=policies, start_ns=start_ns, end_ns=end_ns, effectors=effectors,
        shapley=shapley, with_seed_claim=with_seed_claim, trust_log_policy=trust_log_policy,
    ).report  # fmt: skip


def analyze_report(
    log: RunLog,
    *,
    policies: Sequence[str] = (),
    start_ns: int | None = None,
    end_ns: int | None = None,
    effectors: Sequence[str] | None = None,
    shapley: bool = True,
    with_seed_claim: bool = True,
    trust_log_policy: bool = False,
) -> ReportData:
    """:func:`build_report`, keeping the per-tick analyses the report averages."""
    live = log.config.policy
    notes: list[str] = []
    resolved: dict[str, Policy] = {}
    try:
        resolved[live] = logged_policy(live, trust=trust_log_policy)
    except PolicyError as err:
        if not policies:
            raise
        notes.append(f"the live policy is not analyzed: {err}")
    for p in policies:  # an unknown policy: PolicyError, before any work
        resolved.setdefault(p, get_policy(p))
    pols = list(resolved)
    for p, pol in resolved.items():
        if pol.attributes.generic:
            notes.append(f"policy {p!r} declares no attribution: its weight_share, leader and "
                         f"switches use the generic one ({pol.attributes.describe})")  # fmt: skip
    window = resolve_window(log, start_ns, end_ns)
    prep = prepare(log, effectors=list(effectors) if effectors else None)
    rows: list[dict[str, Any]] = []
    eff_rows: list[dict[str, Any]] = []
    live_results = {}
    results: dict[tuple[str, str], EffectorInfluence] = {}
    policy_errors: list[dict[str, Any]] = []
    def one_effector(eff: str) -> list[tuple[str, EffectorInfluence, list[Any], Any]]:
        parts = []
        for p in pols:
            ei = analyze_effector(prep, eff, resolved[p], shapley=shapley)
            parts.append((p, ei, rows_for(ei, log, window),
                          es.effector_stats(ei, slot_table(prep, eff), window)))  # fmt: skip
        return parts

    # In threads only when every policy is a built-in (pure, and with a batch form): a
    # user's policy may still have its Python function called per tick (the generic
    # attribution, or ticks its batch form defers), and nothing asks it to be thread-safe.
    names = list(prep.specs)
    per_effector = map_effectors(one_effector, names,
                                 threads=all(_builtin(resolved[p]) for p in pols))  # fmt: skip
    for eff, parts in zip(names, per_effector, strict=True):
        for p, ei, ei_rows, ei_stats in parts:
            if ei.tw.errors:
                policy_errors.append({"effector": eff, "policy": p, "ticks": ei.tw.n,
                                      "errors": ei.tw.errors,
                                      "first_error": ei.tw.first_error})  # fmt: skip
                notes.append(f"policy {p!r} failed on {ei.tw.errors} of {ei.tw.n} ticks of "
                             f"{eff!r} (held idle there): {ei.tw.first_error}")  # fmt: skip
            if ei.shapley_note:
                notes.append(ei.shapley_note)
            results[(eff, p)] = ei
            rows += ei_rows
            eff_rows.append(ei_stats)
            if p == live:
                live_results[eff] = ei
    known = {(e, r.tw.policy): r.tw for e, r in live_results.items() if prep.supersede}
    leg_list, leg_note = legs(log, window)
    start0 = int(log.start_ns)
    report = {
        "log": getattr(log, "path", None),
        "live_policy": live,
        "policies": pols,
        "window": {
            "start_s": (window.start_ns - start0) / NS,
            "end_s": (window.end_ns - start0) / NS,
            "duration_s": window.duration_s,
            "start_ns": window.start_ns,
            "end_ns": window.end_ns,
        },
        "max_shapley_behaviors": MAX_SHAPLEY,
        "rows": rows,
        "effectors": eff_rows,
        "mission": mission(log),
        "legs": leg_rows(live_results, leg_list, start0),
        "legs_source": leg_note,
        "seed_claim": seed_claim(log, prep, window, known) if with_seed_claim else None,
        "recovered": bool(getattr(log, "recovered", False)),
        "policy_errors": policy_errors,
        "notes": notes,
    }
    return ReportData(report, results, window)
