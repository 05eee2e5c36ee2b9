"""The seed's claim, measured: vote rate against influence under three live-set rules.

The seed names two problems of fusing votes without lifetimes, and claims that votes with a
lifetime (kept by the effector, one per behavior) remove them:

1. *fast behaviors bias the output because they vote more often*: without supersede every
   live vote counts, so a behavior's priority is multiplied by how many of its votes are live
   at once (``votes_per_tick``, about rate x lifetime) under ``weighted_accumulate``, and by
   how many arrived since the previous tick under ``consume_once``;
2. *a behavior slower than the effector takes part only sporadically*: under
   ``consume_once`` (each vote counts at one tick) its ``presence`` is at most its vote rate
   over the effector's rate.

Under ``weighted`` with supersede each behavior counts exactly one vote, for its whole
lifetime. This module computes presence, weight share and votes per tick of every behavior
under the three, side by side with the behaviors' rates, on the log's own votes and ticks
(the same live-set rules as the policies; ``weighted`` always with supersede here).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bbs_replay.replay import Prepared
from bbs_replay.runlog import RunLog

from .influence import Window, columns, map_effectors, tick_totals, vote_stats
from .ticks import TickWeights, resolve, tick_weights

POLICIES = ("consume_once", "weighted_accumulate", "weighted")
ROW_KEYS = ("effector", "behavior", "policy", "rate_hz", "effector_rate_hz", "vote_rate_hz",
            "mean_lifetime_s", "presence", "weight_share", "votes_per_tick",
            "share_vs_weighted")  # fmt: skip


def spearman(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Spearman rank correlation (average ranks on ties); None with < 3 points or no spread."""
    if len(x) < 3:
        return None

    def ranks(v: Sequence[float]) -> np.ndarray:
        a = np.asarray(v, dtype=np.float64)
        order = np.argsort(a, kind="stable")
        r = np.empty(len(a))
        r[order] = np.arange(len(a), dtype=np.float64)
        for val in np.unique(a):  # average ranks of ties
            m = a == val
            r[m] = r[m].mean()
        return r

    rx, ry = ranks(x), ranks(y)
    if rx.std() == 0 or ry.std() == 0:
        return None
    return float(np.corrcoef(rx, ry)[0, 1])


def seed_claim(
    log: RunLog,
    prep: Prepared,
    window: Window,
    known: Mapping[tuple[str, str], TickWeights] | None = None,
) -> dict[str, Any]:
    """``{"rows": [...], "summary": [...], "findings": [...]}`` (``docs/analyzers.md``).
    ``known`` may hold tick weights already computed, by ``(effector, policy)`` (``weighted``
    ones only if computed with supersede)."""
    known = known or {}
    rates = log.config.rates_hz()
    prep_w = dataclasses.replace(prep, supersede=True)
    rows: list[dict[str, Any]] = []
    summary: list[dict[str, Any]] = []
    findings: list[str] = []
    def measures(eff: str) -> tuple[dict[str, dict[str, dict[str, float | None]]],
                                    dict[str, float]]:  # fmt: skip
        per: dict[str, dict[str, dict[str, float | None]]] = {}
        idle: dict[str, float] = {}
        for pol in POLICIES:
            p = prep_w if pol == "weighted" else prep
            tw = known.get((eff, pol))
            if tw is None and every_totals_apply(p, eff, pol):
                behaviors, sel, npres, share_sum, cnt, n_idle = every_totals(p, eff, pol,
                                                                             window)
                n = max(int(np.count_nonzero(sel)), 1)
                share = share_sum / n
                idle[pol] = n_idle / int(np.count_nonzero(sel)) if sel.any() else 0.0
            else:
                tw = tw or tick_weights(p, eff, pol, outputs=False)
                behaviors, sel = tw.behaviors, window.mask(tw.ticks)
                npres, share, cnt, idle[pol] = _totals(tw, sel)
                n = max(int(np.count_nonzero(sel)), 1)
            pres = npres / n
            per[pol] = {
                b: {"presence": float(pres[j]), "weight_share": float(share[j]),
                    "votes_per_tick": float(cnt[j] / npres[j]) if npres[j] else None}
                for j, b in enumerate(behaviors)
            }  # fmt: skip
        return per, idle

    names = list(prep.specs)
    done = map_effectors(measures, names)  # the three policies here are built-ins
    for eff, (per, idle) in zip(names, done, strict=True):
        stats = vote_stats(log, eff, window)
        eff_rate = rates.get(eff)
        behaviors = list(per["weighted"])
        for b in behaviors:
            vs = stats.get(b, {})
            for pol in POLICIES:
                m = per[pol].get(b, {"presence": 0.0, "weight_share": 0.0, "votes_per_tick": None})
                ref = per["weighted"][b]["weight_share"]
                rows.append({
                    "effector": eff, "behavior": b, "policy": pol,
                    "rate_hz": rates.get(b), "effector_rate_hz": eff_rate,
                    "vote_rate_hz": int(vs.get("votes", 0)) / window.duration_s,
                    "mean_lifetime_s": vs.get("mean_lifetime_s"),
                    "presence": m["presence"], "weight_share": m["weight_share"],
                    "votes_per_tick": m["votes_per_tick"],
                    "share_vs_weighted": (m["weight_share"] / ref  # type: ignore[operator]
                                          if ref else None),
                })  # fmt: skip
        voted = [b for b in behaviors if stats.get(b, {}).get("votes", 0)]
        slow = [b for b in voted if eff_rate and rates.get(b, np.inf) < eff_rate]
        for pol in POLICIES:
            vpt = [per[pol][b]["votes_per_tick"] for b in voted if per[pol].get(b)]
            vpt_f = [v for v in vpt if v is not None]
            pres_slow = [float(per[pol][b]["presence"] or 0.0) for b in slow if per[pol].get(b)]
            summary.append({
                "effector": eff,
                "policy": pol,
                "idle_frac": idle[pol],
                "slow_behaviors": slow,
                "slow_presence": float(np.mean(pres_slow)) if pres_slow else None,
                "max_votes_per_tick": max(vpt_f) if vpt_f else None,
                "rate_presence_corr": spearman(
                    [int(stats[b]["votes"]) / window.duration_s for b in voted],
                    [float(per[pol][b]["presence"] or 0.0) for b in voted]),
            })  # fmt: skip
        findings += _findings(eff, eff_rate, slow, voted, per, idle, rates, stats)
    return {"rows": rows, "summary": summary, "findings": findings}


def _totals(tw: TickWeights, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                     float]:  # fmt: skip
    """Per behavior over the ticks ``sel``: ticks with a live vote, mean weight share, live
    votes counted; and the fraction of idle ticks."""
    n = max(int(np.count_nonzero(sel)), 1)
    tot = tick_totals(tw, sel)
    if tot is not None:  # one compiled pass, the same bits
        idle = tot.idle / tot.ticks if tot.ticks else 0.0
        return tot.live, tot.weight_sum / n, tot.counted, idle
    cols = columns(sel)
    npres = np.count_nonzero(tw.live[:, cols], axis=1)
    share = tw.weight[:, cols].sum(axis=1) / n
    count = tw.count[:, cols]
    cnt = count.sum(axis=1)
    idle = float((count.sum(axis=0) == 0).mean()) if sel.any() else 0.0
    return npres, share, cnt, idle


def every_totals_apply(prep: Prepared, effector: str, policy: str) -> bool:
    """Whether :func:`every_totals` serves ``policy`` on ``effector``: Equation 1 with a
    batch form over a live set without supersede, and two behaviors or more (with one,
    numpy sums the weight row pairwise, not in tick order)."""
    pol = resolve(policy)
    return (pol.attributes.equation1 and pol.batch is not None
            and not pol.uses_supersede(prep.supersede)
            and len(prep.groups[effector]) >= 2)  # fmt: skip


def every_totals(
    prep: Prepared, effector: str, policy: str, window: Window
) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """What :func:`_totals` takes from :func:`~analyzers.ticks.tick_weights` under a live
    set without supersede, from one compiled walk over the votes: the behaviors, the window's
    tick mask, per behavior the ticks with a live vote, the sum of its weight shares and its
    live votes counted, and the idle ticks in the window.

    Why a hand-written fast path: the seed claim's two policies without supersede built a
    live table (about 30 live rows per tick) and five (behaviors x ticks) matrices, only to
    sum them; that was about a fifth of ``build_report``. The kernel
    (``report_kernels.equation1_every_totals``) walks the votes as ``kernels.live_every``
    does and takes each tick's shares as ``kernels.equation1_shares`` does, adding them in
    tick order from +0.0 as numpy sums the F-ordered weight rows."""
    from .report_kernels import equation1_every_totals

    pol = resolve(policy)
    v = prep.own_votes(effector)
    behaviors = prep.behaviors_of(effector)
    ticks = np.ascontiguousarray(prep.ticks[effector], dtype=np.int64)
    sel = window.mask(ticks)
    nb = len(behaviors)
    npres, cnt = np.zeros(nb, dtype=np.int64), np.zeros(nb, dtype=np.int64)
    share = np.zeros(nb)
    n_idle = equation1_every_totals(
        ticks, np.arange(len(v), dtype=np.int64), np.ascontiguousarray(v.arrival_ns),
        np.ascontiguousarray(v.lifetime_ns), np.ascontiguousarray(v.behavior),
        np.ascontiguousarray(v.priority), float(prep.p_max), pol.live_rule == "consume_once",
        sel, npres, share, cnt)  # fmt: skip
    return behaviors, sel, npres, share, cnt, int(n_idle)


def _findings(
    eff: str,
    eff_rate: float | None,
    slow: list[str],
    voted: list[str],
    per: dict[str, dict[str, dict[str, float | None]]],
    idle: dict[str, float],
    rates: Mapping[str, float],
    stats: Mapping[str, Mapping[str, Any]],
) -> list[str]:
    """What the numbers show, and no more."""
    out = []
    if slow:
        co = np.mean([per["consume_once"][b]["presence"] or 0.0 for b in slow])
        wt = np.mean([per["weighted"][b]["presence"] or 0.0 for b in slow])
        rate = f" ({eff_rate:g} Hz)" if eff_rate else ""
        out.append(
            f"{eff}: the {len(slow)} behaviors slower than the effector{rate} are present at "
            f"{100 * co:.1f}% of ticks under consume_once, {100 * wt:.1f}% under weighted "
            f"(lifetimes + supersede); idle ticks {100 * idle['consume_once']:.1f}% vs "
            f"{100 * idle['weighted']:.1f}%"
        )
    acc = [(per["weighted_accumulate"][b]["votes_per_tick"] or 0.0, b) for b in voted]
    if acc:
        k, b = max(acc)
        a_share = per["weighted_accumulate"][b]["weight_share"] or 0.0
        w_share = per["weighted"][b]["weight_share"] or 0.0
        life = stats.get(b, {}).get("mean_lifetime_s")
        rl = f" (about its rate x lifetime, {rates[b] * life:.1f})" if b in rates and life else ""
        ratio = f", {a_share / w_share:.2f}x" if w_share else ""
        out.append(
            f"{eff}: without supersede (weighted_accumulate) {b} has {k:.2f} votes live per "
            f"tick on average{rl}; its weight share is {100 * a_share:.1f}% there against "
            f"{100 * w_share:.1f}% with supersede (weighted){ratio}"
        )
    fast = [b for b in voted if eff_rate and rates.get(b, 0.0) > eff_rate]
    if eff_rate and not fast:
        out.append(
            f"{eff}: no behavior votes faster than the effector ({eff_rate:g} Hz), so the "
            "seed's first problem (a fast voter over-counting) is not exercised here; the "
            "fast_voter scenario exercises it"
        )
    return out
