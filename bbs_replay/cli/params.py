"""Command-line values and options shared by several commands: durations, ``NAME=VALUE``,
the what-if option block, ``--trust-log-policy``."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any, TypeVar

import click

from ..logcut import Selection
from ..replay import WhatIf, WhatIfError
from ..runlog import RunLog
from ..timeutil import MAX_NS

F = TypeVar("F", bound=Callable[..., Any])

_UNITS = {"ns": 1, "us": 1_000, "ms": 1_000_000, "s": 1_000_000_000, "min": 60_000_000_000}
_DUR_RE = re.compile(r"\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*(ns|us|ms|s|min)?\s*\Z")

#: the unit of a bare number in every duration option (``--start 30`` is 30 s)
BARE_UNIT = "s"
DURATION_FORMS = "e.g. 5s, 50ms, 1.5min, 200us, 1000ns; a bare number is seconds"


def parse_duration_ns(text: str, *, what: str) -> int:
    """``"50ms"``, ``"1.5s"``, ``"2min"``, ``"200000ns"``, or a bare number of seconds
    (:data:`BARE_UNIT`, the same for every option), to integer nanoseconds."""
    m = _DUR_RE.match(text)
    if not m:
        raise click.BadParameter(f"{what}: {text!r} is not a duration ({DURATION_FORMS})")
    number, unit = m.groups()
    value = float(number) * _UNITS[unit or BARE_UNIT]
    if not math.isfinite(value):
        raise click.BadParameter(f"{what}: {text!r} is not finite")
    if abs(value) > MAX_NS:
        raise click.BadParameter(f"{what}: {text!r} is too long (at most 2**62 ns, 146 years)")
    return round(value)


class Duration(click.ParamType):  # type: ignore[type-arg]  # generic from click 8.3
    """A duration option's type: the one syntax of :func:`parse_duration_ns`, to int ns.
    ``minimum`` (ns) refuses shorter values, e.g. ``minimum=1`` for "> 0"."""

    name = "duration"

    def __init__(self, minimum: int | None = None) -> None:
        self.minimum = minimum

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "DUR"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        what = param.opts[0] if param is not None and param.opts else "duration"
        try:
            ns = parse_duration_ns(str(value), what=what)
        except click.BadParameter as err:
            self.fail(err.message.split(": ", 1)[-1], param, ctx)
        if self.minimum is not None and ns < self.minimum:
            self.fail(f"{value!r} is too short (at least {self.minimum} ns)", param, ctx)
        return ns


DURATION = Duration()


def window_options(fn: F) -> F:
    """``--start``/``--end``: a window ``[start, end)`` from the log's start, the one
    declaration ``report``, ``replay``, ``view``, ``cat`` and ``filter`` share."""
    fn = click.option(
        "--end", "end", type=DURATION, default=None,
        help="Window end (exclusive), from the log's start (" + DURATION_FORMS + ").",
    )(fn)  # fmt: skip
    return click.option(
        "--start", "start", type=DURATION, default=None,
        help="Window start, from the log's start (" + DURATION_FORMS + ").",
    )(fn)  # fmt: skip


_HZ_RE = re.compile(r"\s*(\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*hz\s*\Z", re.IGNORECASE)


def parse_ticks(text: str, *, what: str = "--ticks") -> str | int:
    """``logged``, ``arrivals``, a rate (``50hz``) or a period (``20ms``): what
    :func:`bbs_replay.replay.prepare` takes as ``ticks`` (a rate or period as ns)."""
    t = text.strip().lower()
    if t in ("logged", "arrivals"):
        return t
    m = _HZ_RE.match(t)
    if m:
        hz = float(m.group(1))
        if not 0 < hz < 1e9:
            raise click.BadParameter(f"{what}: {text!r} is not a rate between 0 and 1 GHz")
        return max(1, round(1e9 / hz))
    try:
        period = parse_duration_ns(t, what=what)
    except click.BadParameter:
        raise click.BadParameter(
            f"{what}: {text!r} is not logged, arrivals, a rate (50hz) or a period (20ms)"
        ) from None
    if period <= 0:
        raise click.BadParameter(f"{what}: the period must be > 0, got {text!r}")
    return period


def ticks_label(ticks: str | int) -> str:
    """How a replay row names its ticks: ``logged``, ``arrivals``, ``period_ns=N``."""
    return ticks if isinstance(ticks, str) else f"period_ns={ticks}"


def ticks_option(fn: F) -> F:
    """``--ticks``: where to fuse (the logged ticks by default)."""
    opt = click.option(
        "--ticks",
        "ticks",
        default="logged",
        show_default=True,
        metavar="WHEN",
        help="Fuse at the logged ticks, at each vote arrival ('arrivals': an event-driven "
        "effector's own schedule), or at a rate or period (50hz, 20ms).",
    )
    return opt(fn)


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


# --------------------------------------------------------------------------- what-if block

#: the command-line flag of each WhatIf field (library errors name fields; we name flags)
WHAT_IF_FLAGS = {
    "drop": "--drop",
    "set_priority": "--set-priority",
    "scale_priority": "--scale-priority",
    "scale_lifetime": "--scale-lifetime",
    "add_latency_ns": "--add-latency",
    "p_max": "--p-max",
    "supersede": "--supersede",
}


def what_if_message(err: WhatIfError) -> str:
    """A :class:`WhatIfError` in the command line's words."""
    flag = WHAT_IF_FLAGS.get(err.field, err.field)
    return f"{flag}{' ' + err.subject if err.subject else ''}: {err.problem}"


def what_if_options(fn: F) -> F:
    """The what-if options, the one declaration every command that changes votes uses;
    :func:`build_what_if` turns them into a :class:`WhatIf`."""
    options = [
        click.option(
            "--drop", multiple=True, metavar="B", help="What-if: drop behavior B's votes."
        ),
        click.option(
            "--set-priority",
            multiple=True,
            metavar="B=P",
            help="What-if: every vote of B gets priority P.",
        ),
        click.option(
            "--scale-priority",
            multiple=True,
            metavar="B=F",
            help="What-if: multiply B's priorities by F (saturating at p_max).",
        ),
        click.option(
            "--scale-lifetime",
            multiple=True,
            metavar="[B=]F",
            help="What-if: multiply lifetimes by F (of B, or of all).",
        ),
        click.option(
            "--add-latency",
            multiple=True,
            metavar="[B=]DUR",
            help="What-if: delay arrivals by DUR, e.g. 50ms (of B, or of all; a bare number is "
            "seconds).",
        ),
        click.option(
            "--p-max", type=float, default=None, help="What-if: another maximum priority."
        ),
        click.option(
            "--supersede/--no-supersede",
            default=None,
            help="What-if: one vote slot per behavior on or off.",
        ),
    ]
    for opt in reversed(options):
        fn = opt(fn)
    return fn


def trust_option(fn: F) -> F:
    """``--trust-log-policy``: let a log's own ``module:function`` policy name be imported."""
    opt = click.option(
        "--trust-log-policy",
        is_flag=True,
        default=False,
        help="Import the policy module the log names (module:function). Off by default: a "
        "log's names are data, and importing a module runs its code.",
    )
    return opt(fn)


def build_what_if(
    drop: tuple[str, ...],
    set_priority: tuple[str, ...],
    scale_priority: tuple[str, ...],
    scale_lifetime: tuple[str, ...],
    add_latency: tuple[str, ...],
    p_max: float | None,
    supersede: bool | None,
) -> WhatIf:
    sp = parse_assignments(set_priority, what="--set-priority")
    kp = parse_assignments(scale_priority, what="--scale-priority")
    sl = parse_assignments(scale_lifetime, what="--scale-lifetime", allow_bare=True)
    al = parse_assignments(add_latency, what="--add-latency", allow_bare=True)
    return WhatIf(
        drop=drop,
        set_priority={b: parse_float(x, what=f"--set-priority {b}") for b, x in sp.items()},
        scale_priority={b: parse_float(x, what=f"--scale-priority {b}") for b, x in kp.items()},
        scale_lifetime={
            b: parse_float(x, what=_named("--scale-lifetime", b)) for b, x in sl.items()
        },
        add_latency_ns={
            b: parse_duration_ns(x, what=_named("--add-latency", b)) for b, x in al.items()
        },
        p_max=p_max,
        supersede=supersede,
    )


def _named(option: str, behavior: str) -> str:
    return option if behavior == "*" else f"{option} {behavior}"


def resolve_window(
    log: RunLog, start: int | None, end: int | None
) -> tuple[int | None, int | None]:
    """``--start``/``--end`` (offsets from the log's start) as absolute log times."""
    if start is not None and end is not None and end <= start:
        raise click.BadParameter(
            f"the window is empty: --end ({end / 1e9:g} s) must be after --start "
            f"({start / 1e9:g} s)"
        )
    t0 = int(log.start_ns)
    return (None if start is None else t0 + start, None if end is None else t0 + end)


def selection_options(fn: F) -> F:
    """What ``bbs cat`` and ``bbs filter`` select: a window, behaviors, effectors, topics
    (:func:`build_selection` makes the :class:`~bbs_replay.logcut.Selection`)."""
    options = [
        click.option(
            "--behavior", "behaviors", multiple=True, metavar="B",
            help="Only behavior B's votes and events (repeatable).",
        ),
        click.option(
            "--effector", "effectors", multiple=True, metavar="E",
            help="Only effector E's outputs, votes and events (repeatable).",
        ),
        click.option(
            "--topic", "topics", multiple=True, metavar="GLOB",
            help="Only topics matching GLOB, e.g. '/bbs/votes/speed/*' (repeatable).",
        ),
    ]  # fmt: skip
    for opt in reversed(options):
        fn = opt(fn)
    return window_options(fn)


def build_selection(
    log: RunLog,
    start: int | None,
    end: int | None,
    behaviors: tuple[str, ...],
    effectors: tuple[str, ...],
    topics: tuple[str, ...],
) -> Selection:
    a, b = resolve_window(log, start, end)
    return Selection(
        a, b, tuple(dict.fromkeys(behaviors)), tuple(dict.fromkeys(effectors)), tuple(topics)
    )
