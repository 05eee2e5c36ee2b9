"""The summary of a sweep: one row per policy and setting (``docs/sweeps.md``).

Computed in plain Python over the runs in grid order, so the same runs give the same table
bit for bit, wherever they ran.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

Z95 = 1.959963984540054  # the 97.5% quantile of the standard normal

SUMMARY_KEYS = (
    "policy", "setting", "runs", "errors", "successes", "success_rate", "success_lo",
    "success_hi", "collisions", "collision_runs", "docked", "finish_median_s", "finish_q1_s",
    "finish_q3_s", "min_clearance_m", "min_clearance_median_m", "buoys_passed_mean",
)  # fmt: skip


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float | None, float | None]:
    """The Wilson score interval of a success rate (95% by default); ``None`` for no runs."""
    if n <= 0:
        return None, None
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def quantile(sorted_xs: Sequence[float], q: float) -> float | None:
    """Linear interpolation between closest ranks (numpy's default), on sorted values."""
    if not sorted_xs:
        return None
    pos = (len(sorted_xs) - 1) * q
    lo = math.floor(pos)
    hi = min(lo + 1, len(sorted_xs) - 1)
    return sorted_xs[lo] + (sorted_xs[hi] - sorted_xs[lo]) * (pos - lo)


def _group(rows: list[Mapping[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if r.get("error") is None]
    n = len(ok)
    wins = sum(1 for r in ok if r.get("success"))
    lo, hi = wilson(wins, n)
    finish = sorted(
        float(r["time_to_finish_s"]) for r in ok if r.get("time_to_finish_s") is not None
    )
    clear = sorted(float(r["min_clearance_m"]) for r in ok if r.get("min_clearance_m") is not None)
    collisions = [int(r.get("collisions") or 0) for r in ok]
    buoys = [int(r.get("buoys_passed") or 0) for r in ok]
    return {
        "runs": len(rows),
        "errors": len(rows) - n,
        "successes": wins,
        "success_rate": wins / n if n else None,
        "success_lo": lo,
        "success_hi": hi,
        "collisions": sum(collisions),
        "collision_runs": sum(1 for c in collisions if c > 0),
        "docked": sum(1 for r in ok if r.get("docked")),
        "finish_median_s": quantile(finish, 0.5),
        "finish_q1_s": quantile(finish, 0.25),
        "finish_q3_s": quantile(finish, 0.75),
        "min_clearance_m": clear[0] if clear else None,
        "min_clearance_median_m": quantile(clear, 0.5),
        "buoys_passed_mean": sum(buoys) / n if n else None,
    }


def summarize(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (policy, setting), in the order they first appear in ``rows``."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((str(r["policy"]), str(r["setting"])), []).append(r)
    return [{"policy": p, "setting": s, **_group(g)} for (p, s), g in groups.items()]


def _fmt(x: Any, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def _split(label: str) -> dict[str, str]:
    return dict(kv.split("=", 1) for kv in label.split("; ")) if label else {}


def _short(key: str, keys: Sequence[str]) -> str:
    """The key's last part, or its last two where another key ends the same."""
    last = key.rsplit(".", 1)[-1]
    if sum(1 for k in keys if k.rsplit(".", 1)[-1] == last) == 1:
        return last
    return ".".join(key.split(".")[-2:])


def summary_table(summary: Sequence[Mapping[str, Any]]) -> tuple[list[list[str]], list[str]]:
    """Text cells and header for ``output.text_table``: a column per swept key (named by
    its last part), then the figures."""
    keys = list(dict.fromkeys(k for r in summary for k in _split(r["setting"])))
    header = ["policy", *(_short(k, keys) for k in keys), "runs", "success", "95% CI", "collided",
              "finish med", "q1-q3 s", "clear m"]  # fmt: skip
    table = []
    for r in summary:
        setting = _split(r["setting"])
        rate = r["success_rate"]
        ci = (
            "-"
            if r["success_lo"] is None
            else f"{100 * r['success_lo']:.0f}-{100 * r['success_hi']:.0f}%"
        )
        q = "-" if r["finish_q1_s"] is None else f"{r['finish_q1_s']:.1f}-{r['finish_q3_s']:.1f}"
        errors = f" ({r['errors']} err)" if r["errors"] else ""
        table.append([
            r["policy"], *(setting.get(k, "-") for k in keys), f"{r['runs']}{errors}",
            "-" if rate is None else f"{100 * rate:.0f}%", ci,
            f"{r['collision_runs']}", _fmt(r["finish_median_s"], ".1f"), q,
            _fmt(r["min_clearance_m"], ".2f"),
        ])  # fmt: skip
    return table, header


def verdict(summary: Sequence[Mapping[str, Any]]) -> list[str]:
    """The safest cell (highest lower success bound, then fewest runs that collided) and the
    fastest (lowest median time to finish among those docking in most runs)."""
    cells = [r for r in summary if r["success_lo"] is not None]
    if len(cells) < 2:
        return []

    def name(r: Mapping[str, Any]) -> str:
        return str(r["policy"]) + (f" [{r['setting']}]" if r["setting"] else "")

    safe = max(cells, key=lambda r: (r["success_lo"], -r["collision_runs"]))
    out = [
        f"safest: {name(safe)}: {100 * safe['success_rate']:.0f}% success "
        f"(95% CI {100 * safe['success_lo']:.0f}-{100 * safe['success_hi']:.0f}%), "
        f"{safe['collision_runs']} of {safe['runs'] - safe['errors']} runs collided"
    ]
    finishing = [r for r in cells if r["finish_median_s"] is not None]
    if finishing:
        best_docked = max(r["docked"] for r in finishing)
        fast = min(
            (r for r in finishing if 2 * r["docked"] >= best_docked),
            key=lambda r: r["finish_median_s"],
        )
        out.append(
            f"fastest: {name(fast)}: median {fast['finish_median_s']:.1f} s to dock "
            f"({fast['docked']} of {fast['runs'] - fast['errors']} runs docked)"
        )
    return out
