"""Sensors, behaviors and effectors: the three parts of an agent (seed, Diagram 1).

Lifecycle, the same for all three (the framework owns the loop; users never call ``step``):

- ``__init__``: store configuration only. Nothing heavy, no I/O, no state that a run changes.
- ``setup()``: called at the start of every run (and, for a behavior, on each restart after a
  fault). Open resources and reset any state kept between steps here, so that two runs of the
  same agent with the same seed are identical.
- each activation, at ``phase_ns + n * period_ns`` (+ seeded jitter in ``[0, jitter_ns]``):
  a sensor's ``sample(t_ns)`` returns its reading; a behavior's ``step(t_ns, readings)``
  returns ballots; an effector fuses its live votes and ``apply`` receives the output.
  None of these may block.
- ``shutdown()``: called once at the end of a run, even after an error.
"""

from __future__ import annotations

import numbers
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping
from typing import Any, ClassVar, Literal

from .errors import ConfigError
from .fusion import NAME_RE, Idle
from .records import EffectorOutput, Reading
from .vote import Ballot

FieldType = Literal[
    "double", "int64", "bool", "string", "repeated double", "repeated int64", "repeated string"
]
FIELD_TYPES: frozenset[str] = frozenset(FieldType.__args__)  # type: ignore[attr-defined]
_I64 = 2**63


def _double(v: object) -> bool:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        return False
    try:
        float(v)
    except (OverflowError, TypeError, ValueError):
        return False
    return True


def _int64(v: object) -> bool:
    return (not isinstance(v, bool) and isinstance(v, numbers.Integral)
            and -_I64 <= int(v) < _I64)  # fmt: skip


def _bool(v: object) -> bool:
    return isinstance(v, bool) or type(v).__name__ == "bool_"  # numpy's bool


def _string(v: object) -> bool:
    if not isinstance(v, str):
        return False
    try:
        v.encode()
    except UnicodeEncodeError:  # a lone surrogate: not UTF-8
        return False
    return True


_SCALAR_CHECKS: dict[str, Callable[[object], bool]] = {
    "double": _double, "int64": _int64, "bool": _bool, "string": _string,
}  # fmt: skip


def check_reading(fields: Mapping[str, str], data: object) -> str | None:
    """The problem with a sensor's reading ``data`` against its declared ``fields``, or
    ``None``: it must be a mapping of declared field names (missing ones are the type's
    default, as in protobuf) to values of the declared type that the log can hold (an
    int64 in range, a double, a bool, a UTF-8 string, or a list of them). Never raises."""
    if type(data) is dict and _plain_ok(fields, data):
        return None
    if not isinstance(data, Mapping):
        return f"must be a mapping of its fields, got {type(data).__name__}"
    try:
        items = list(data.items())
    except Exception as err:  # a user's mapping may raise anything
        return f"cannot be read: {type(err).__name__}"
    for key, value in items:
        ftype = fields.get(key) if isinstance(key, str) else None
        if ftype is None:
            return f"has field {str(key)[:60]!r}, which the sensor does not declare"
        repeated = ftype.startswith("repeated ")
        check = _SCALAR_CHECKS.get(ftype[9:] if repeated else ftype)
        if check is None:
            return f"field {key!r} has an unknown declared type {ftype!r}"
        if repeated:
            if isinstance(value, str | bytes | Mapping) or not isinstance(value, Iterable):
                return f"field {key!r} must be a list ({ftype}), got {type(value).__name__}"
            try:
                bad = next((x for x in value if not check(x)), _OK)
            except Exception as err:
                return f"field {key!r} cannot be read: {type(err).__name__}"
            if bad is not _OK:
                return f"field {key!r} ({ftype}) holds {type(bad).__name__} {_show(bad)}"
        elif not check(value):
            return f"field {key!r} must be {ftype}, got {type(value).__name__} {_show(value)}"
    return None


_OK = object()

# Why a fast path: every reading of every sensor is checked (user code is never trusted), and
# the general check (ABC ``isinstance`` per value, ``float()`` to probe each double) was the
# largest single cost of a simulated run. ``_plain_ok`` accepts, with exact-type tests only,
# the common case of a plain dict of plain values (``float``, ``int`` in int64 range, ``bool``,
# ASCII ``str``, and lists of them); it returns False for anything else, which then goes
# through the general check above, so it accepts exactly a subset of what that accepts.
_PLAIN: dict[str, type] = {"double": float, "int64": int, "bool": bool, "string": str}


def _plain_value(ftype: type, v: object) -> bool:
    t = type(v)
    if t is not ftype:
        return ftype is float and t is int and -_I64 <= v < _I64  # type: ignore[operator]
    if t is int:
        return -_I64 <= v < _I64  # type: ignore[operator]
    if t is str:
        return v.isascii()  # type: ignore[attr-defined,no-any-return]
    return True


#: a declared type: (repeated, the plain Python type of its values)
_KINDS: dict[str, tuple[bool, type]] = {
    **{k: (False, t) for k, t in _PLAIN.items()},
    **{f"repeated {k}": (True, t) for k, t in _PLAIN.items()},
}
_JUST_FLOAT = {float}


def _plain_ok(fields: Mapping[str, str], data: dict[Any, Any]) -> bool:
    kinds = _KINDS
    for key, value in data.items():
        ftype = fields.get(key) if type(key) is str else None
        kind = kinds.get(ftype) if type(ftype) is str else None
        if kind is None:
            return False
        repeated, want = kind
        if repeated:
            if type(value) is not list:
                return False
            if want is float:
                # the element types, gathered in C: a list of floats passes at once
                if (value and set(map(type, value)) != _JUST_FLOAT
                        and not all(_plain_value(float, x) for x in value)):  # fmt: skip
                    return False
            elif not all(_plain_value(want, x) for x in value):
                return False
        elif not _plain_value(want, value):
            return False
    return True


def _show(x: object) -> str:
    try:
        return repr(x)[:40]
    except Exception:
        return "?"


class Component(ABC):  # noqa: B024 - abstract by role; the hooks have no-op defaults
    """Common to every component: a name and a schedule in integer nanoseconds."""

    kind: ClassVar[str] = "component"

    def __init__(
        self,
        name: str,
        period_ns: int,
        *,
        phase_ns: int = 0,
        jitter_ns: int = 0,
        periodic: bool = True,
    ):
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise ConfigError(f"{self.kind} name {name!r} must match [a-z][a-z0-9_]*")
        if not periodic:  # an event-driven effector: no schedule of its own
            if period_ns != 0 or phase_ns != 0 or jitter_ns != 0:
                raise ConfigError(f"{self.kind} {name!r}: an event-driven effector has no "
                                  "period, phase or jitter (give period_ns=None)")  # fmt: skip
            period_ns, phase_ns, jitter_ns = 1, 0, 0
        for field, value, low in (
            ("period_ns", period_ns, 1),
            ("phase_ns", phase_ns, 0),
            ("jitter_ns", jitter_ns, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ConfigError(
                    f"{self.kind} {name!r}: {field} must be an int >= {low} ns, got {value!r}"
                )
        if jitter_ns >= period_ns:
            raise ConfigError(
                f"{self.kind} {name!r}: jitter_ns ({jitter_ns}) must be < period_ns ({period_ns})"
            )
        self.name = name
        self.period_ns = period_ns if periodic else 0
        self.phase_ns = phase_ns
        self.jitter_ns = jitter_ns

    def setup(self) -> None:
        """Reset state and open resources; runs at the start of every run."""

    def shutdown(self) -> None:
        """Release resources; runs at the end of every run."""

    def describe(self) -> dict[str, Any]:
        """This component's entry in the run's ``agent`` JSON."""
        return {
            "name": self.name,
            "kind": self.kind,
            "class": f"{type(self).__module__}.{type(self).__qualname__}",
            "period_ns": self.period_ns,
            "phase_ns": self.phase_ns,
            "jitter_ns": self.jitter_ns,
        }


class Sensor(Component):
    """Measures the environment. ``fields`` declares the reading's fields and their types
    (used for the sensor's self-describing log schema)."""

    kind: ClassVar[str] = "sensor"
    fields: ClassVar[Mapping[str, FieldType]] = {}

    @abstractmethod
    def sample(self, t_ns: int) -> Mapping[str, Any]:
        """Return the reading at ``t_ns``: a mapping of the declared fields."""

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "fields": dict(self.fields)}


class Behavior(Component):
    """Reads the latest readings of the sensors it uses and casts votes.

    ``latency_ns``: a vote cast at ``t`` arrives at the effector at ``t + latency_ns``.
    ``on_fault``: ``"disable"`` (default) or ``"restart"`` (``setup()`` again, at most
    ``max_restarts`` times, then disabled). ``enabled``: whether it starts switched on.
    ``rank``: its tie-break rank for policies that break priority ties by configuration
    order, such as ``twist_mux`` (lower first; ``None``: after the ranked ones, by name).
    """

    kind: ClassVar[str] = "behavior"

    def __init__(
        self,
        name: str,
        period_ns: int,
        *,
        phase_ns: int = 0,
        jitter_ns: int = 0,
        sensors: Iterable[str] = (),
        latency_ns: int = 0,
        on_fault: Literal["disable", "restart"] = "disable",
        max_restarts: int = 3,
        enabled: bool = True,
        rank: int | None = None,
    ) -> None:
        super().__init__(name, period_ns, phase_ns=phase_ns, jitter_ns=jitter_ns)
        if rank is not None and (isinstance(rank, bool) or not isinstance(rank, int)):
            raise ConfigError(f"behavior {name!r}: rank must be an int or None, got {rank!r}")
        if isinstance(latency_ns, bool) or not isinstance(latency_ns, int) or latency_ns < 0:
            raise ConfigError(
                f"behavior {name!r}: latency_ns must be an int >= 0, got {latency_ns!r}"
            )
        if on_fault not in ("disable", "restart"):
            raise ConfigError(
                f"behavior {name!r}: on_fault must be 'disable' or 'restart', got {on_fault!r}"
            )
        self.sensors = tuple(sensors)
        self.latency_ns = latency_ns
        self.on_fault = on_fault
        self.max_restarts = max_restarts
        self.enabled = enabled
        self.rank = rank

    @abstractmethod
    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> Iterable[Ballot] | None:
        """Return this activation's ballots (or ``None``). ``readings`` maps each sensor in
        ``self.sensors`` to its latest reading, ``None`` before its first sample."""

    def describe(self) -> dict[str, Any]:
        out = {
            **super().describe(),
            "sensors": list(self.sensors),
            "latency_ns": self.latency_ns,
            "on_fault": self.on_fault,
            "enabled": self.enabled,
        }
        if self.rank is not None:
            out["rank"] = self.rank
        return out


class Effector(Component):
    """Fuses its live votes each tick, clamps to ``[lo, hi]``, and hands the output to
    ``apply`` (override it, or pass ``on_output``, to drive hardware or a simulation).

    ``period_ns=None`` makes it **event-driven**: it has no period and ticks at each instant
    a vote arrives (once per instant, after every arrival of that instant), like a ROS
    ``twist_mux`` that publishes only when an input arrives; when its policy is idle at such
    a tick it outputs nothing (it has no clock on which to hold a value). ``sensors`` names
    the sensors its policy reads through ``FuseContext.readings`` (e.g. lock topics)."""

    kind: ClassVar[str] = "effector"

    def __init__(
        self,
        name: str,
        period_ns: int | None,
        *,
        lo: float = float("-inf"),
        hi: float = float("inf"),
        idle: Idle | None = None,
        phase_ns: int = 0,
        jitter_ns: int = 0,
        on_output: Any = None,
        sensors: Iterable[str] = (),
    ) -> None:
        super().__init__(name, 0 if period_ns is None else period_ns, phase_ns=phase_ns,
                         jitter_ns=jitter_ns, periodic=period_ns is not None)  # fmt: skip
        self.trigger = "period" if period_ns is not None else "arrival"
        self.sensors = tuple(sensors)
        if not lo <= hi:
            raise ConfigError(f"effector {name!r}: lo ({lo}) must be <= hi ({hi})")
        self.lo = float(lo)
        self.hi = float(hi)
        self.idle = idle if idle is not None else Idle.hold()
        self._on_output = on_output
        self.last: EffectorOutput | None = None

    def setup(self) -> None:
        self.last = None

    def apply(self, output: EffectorOutput) -> None:
        """Receives every output; the default keeps it in ``self.last`` and calls
        ``on_output`` if one was given."""
        self.last = output
        if self._on_output is not None:
            self._on_output(output)

    @property
    def event_driven(self) -> bool:
        return self.trigger == "arrival"

    def describe(self) -> dict[str, Any]:
        out = {**super().describe(), "lo": self.lo, "hi": self.hi, "idle": self.idle.to_json()}
        if self.event_driven:
            out["trigger"] = self.trigger
        if self.sensors:
            out["sensors"] = list(self.sensors)
        return out
