"""The mission metrics of closed-loop runs as a text table (``bbs demo``, ``bbs resim``)."""

from __future__ import annotations

from typing import Any

MISSION_HEADER = ["policy", "buoys", "collisions", "docked", "finish s", "min clear m", "path m"]


def _num(x: Any, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def mission_row(name: str, m: dict[str, Any]) -> list[str]:
    """``m`` is a world's mission metrics; a missing metric shows as ``-``."""
    return [
        name,
        f"{_num(m.get('buoys_passed'), 'd')}/{_num(m.get('buoys_total'), 'd')}",
        _num(m.get("collisions"), "d"),
        "-" if m.get("docked") is None else ("yes" if m["docked"] else "no"),
        _num(m.get("time_to_finish_s"), ".1f"),
        _num(m.get("min_clearance_m"), ".2f"),
        _num(m.get("path_length_m"), ".0f"),
    ]
