"""Parsing of command-line values shared by several commands: durations, ``NAME=VALUE``."""

from __future__ import annotations

import math
import re

import click

_UNITS = {"ns": 1, "us": 1_000, "ms": 1_000_000, "s": 1_000_000_000, "min": 60_000_000_000}
_DUR_RE = re.compile(r"\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*(ns|us|ms|s|min)?\s*\Z")


def parse_duration_ns(text: str, *, what: str, default_unit: str = "s") -> int:
    """``"50ms"``, ``"1.5s"``, ``"200000ns"``, or a bare number in ``default_unit``."""
    m = _DUR_RE.match(text)
    if not m:
        raise click.BadParameter(
            f"{what}: {text!r} is not a duration (use e.g. 50ms, 1.5s, 2min, 1000ns)"
        )
    number, unit = m.groups()
    value = float(number) * _UNITS[unit or default_unit]
    if not math.isfinite(value):
        raise click.BadParameter(f"{what}: {text!r} is not finite")
    return round(value)


def parse_assignments(
    items: tuple[str, ...], *, what: str, allow_bare: bool = False
) -> dict[str, str]:
    """``("a=1", "b=2")`` to ``{"a": "1", "b": "2"}``; with ``allow_bare`` a value without
    ``NAME=`` applies to every behavior and is keyed ``"*"``."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            if not allow_bare:
                raise click.BadParameter(f"{what}: expected NAME=VALUE, got {item!r}")
            name, value = "*", item
        name, value = name.strip(), value.strip()
        if not name or not value:
            raise click.BadParameter(f"{what}: expected NAME=VALUE, got {item!r}")
        out[name] = value
    return out


def parse_float(text: str, *, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise click.BadParameter(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise click.BadParameter(f"{what}: {text!r} is not finite")
    return value
