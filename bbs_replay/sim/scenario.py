"""Scenarios: TOML files that say everything about a simulated run.

A scenario file has the tables ``[scenario]`` (name, seed, duration, policy, p_max, physics
rate), ``[world]`` (canal, start pose, current, buoys, obstacles, dock), ``[boat]``,
``[sensors.*]``, ``[effectors.*]`` and ``[behaviors.*]``. Every key has a default except the
world's ``buoys``; the built-in scenarios spell every key out anyway (``docs/simulation.md``
lists them all).

Loading validates everything and refuses a bad file with one :class:`ConfigError` line naming
the file, the key and the problem, e.g.
``default.toml: world.buoys[2]: buoy at y=45.0 is outside the canal (0..30)``.

The schema *is* the frozen dataclasses below: a field's type gives the TOML type, its
``metadata`` the bound, its default the default.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import BBSError, ConfigError
from ..fusion import NAME_RE
from ..policies import get_policy
from ..timeutil import hz, seconds

BUOY_COLORS = ("red", "green")

# Bounds (docs/simulation.md): every number is finite and, unless its own bound says
# otherwise, within +-MAX_NUMBER; sizes are capped so that a scenario never takes gigabytes.
MAX_SCENARIO_BYTES = 1 << 20  # the file
MAX_NUMBER = 1e6
MAX_DURATION_S = 86_400.0  # one simulated day
MIN_RATE_HZ, MAX_RATE_HZ = 0.001, 10_000.0  # a period from 1000 s down to 0.1 ms
MAX_PHASE_MS = 3_600_000.0  # one hour
MAX_LIFETIME_S = 3_600.0
MAX_LATENCY_MS = 60_000.0
MAX_ITEMS = 1_000  # buoys, obstacles
MAX_MESSAGES = 10_000_000  # estimated messages of a run: duration x the components' rates
DOCK_COLOR = "yellow"


def _gt(low: float) -> Any:
    return {"gt": low}


def _ge(low: float) -> Any:
    return {"ge": low}


def _unit() -> Any:
    return {"ge": 0.0, "le": 1.0}


def _num(default: float, **bound: float) -> Any:
    return field(default=default, metadata=bound)


# --------------------------------------------------------------------------- meta


@dataclass(frozen=True)
class MetaSpec:
    """``[scenario]``: what the run is."""

    name: str = "unnamed"
    description: str = ""
    seed: int = field(default=0, metadata={"ge": 0, "le": 2**63 - 1})
    duration_s: float = _num(240.0, gt=0.0, le=MAX_DURATION_S)
    policy: str = "weighted"
    p_max: float = _num(100.0, gt=0.0, le=1e9)
    physics_hz: float = _num(100.0, ge=1.0, le=10000.0)
    snapshot_hz: float = _num(10.0, gt=0.0, le=10.0)


# --------------------------------------------------------------------------- world


@dataclass(frozen=True)
class StartSpec:
    """``[world.start]``: the boat's initial pose."""

    x: float = 5.0
    y: float = 15.0
    heading_deg: float = _num(0.0, ge=-360.0, le=360.0)
    speed_mps: float = _num(0.0, ge=0.0)


@dataclass(frozen=True)
class CurrentSpec:
    """``[world.current]``: a uniform water current (m/s) that carries the boat."""

    vx: float = _num(0.0, ge=-100.0, le=100.0)
    vy: float = _num(0.0, ge=-100.0, le=100.0)


@dataclass(frozen=True)
class BuoySpec:
    """``[[world.buoys]]``: a mark to pass, in list order."""

    x: float
    y: float
    color: str = "red"
    radius: float = _num(0.5, gt=0.0)


@dataclass(frozen=True)
class ObstacleSpec:
    """``[[world.obstacles]]``: a rock (``vx = vy = 0``) or a slow craft that moves at
    ``(vx, vy)`` and turns back at the banks and at the canal's ends."""

    name: str
    x: float
    y: float
    radius: float = _num(1.5, gt=0.0)
    vx: float = _num(0.0, ge=-100.0, le=100.0)
    vy: float = _num(0.0, ge=-100.0, le=100.0)


@dataclass(frozen=True)
class DockSpec:
    """``[world.dock]``: the berth at the end. Docked = boat centre within ``radius`` of
    it at a speed below ``max_speed_mps``; the run ends ``hold_s`` after docking."""

    x: float = 195.0
    y: float = 15.0
    radius: float = _num(3.0, gt=0.0)
    max_speed_mps: float = _num(0.3, gt=0.0)
    hold_s: float = _num(1.0, ge=0.0)


@dataclass(frozen=True)
class WorldSpec:
    """``[world]``: a straight canal along x from 0 to ``length_m``, banks at y=0 and
    y=``width_m``."""

    length_m: float = _num(200.0, gt=0.0)
    width_m: float = _num(30.0, gt=0.0)
    pass_distance_m: float = _num(4.0, gt=0.0)
    start: StartSpec = field(default_factory=StartSpec)
    current: CurrentSpec = field(default_factory=CurrentSpec)
    buoys: tuple[BuoySpec, ...] = ()
    obstacles: tuple[ObstacleSpec, ...] = ()
    dock: DockSpec = field(default_factory=DockSpec)


# --------------------------------------------------------------------------- boat


@dataclass(frozen=True)
class BoatSpec:
    """``[boat]``: first-order lags towards the commanded speed and turn rate."""

    radius_m: float = _num(1.0, gt=0.0)
    max_speed_mps: float = _num(3.0, gt=0.0)
    max_turn_rate_dps: float = _num(30.0, gt=0.0, le=3600.0)
    speed_tau_s: float = _num(1.0, gt=0.0)
    turn_tau_s: float = _num(0.8, gt=0.0)
    min_steer_speed_mps: float = _num(0.2, ge=0.0)
    full_steer_speed_mps: float = _num(0.8, gt=0.0)


# --------------------------------------------------------------------------- components


@dataclass(frozen=True)
class CameraSpec:
    """``[sensors.camera]``: a blob finder for buoys and the dock."""

    rate_hz: float = _num(10.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    jitter_ms: float = _num(0.0, ge=0.0)
    fov_deg: float = _num(100.0, gt=0.0, le=360.0)
    range_m: float = _num(50.0, gt=0.0)
    dock_range_m: float = _num(80.0, gt=0.0)
    p_detect: float = field(default=0.95, metadata=_unit())
    bearing_noise_deg: float = _num(1.5, ge=0.0)
    range_noise_frac: float = _num(0.05, ge=0.0)


@dataclass(frozen=True)
class PositionSpec:
    """``[sensors.position]``: x, y, heading and speed through the water."""

    rate_hz: float = _num(20.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    jitter_ms: float = _num(0.0, ge=0.0)
    xy_noise_m: float = _num(0.3, ge=0.0)
    heading_noise_deg: float = _num(1.0, ge=0.0)
    speed_noise_mps: float = _num(0.05, ge=0.0)


@dataclass(frozen=True)
class SonarSpec:
    """``[sensors.sonar]``: a fan of beams giving ranges to banks and obstacles."""

    rate_hz: float = _num(10.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    jitter_ms: float = _num(0.0, ge=0.0)
    beams: int = field(default=19, metadata={"ge": 2, "le": 1000})
    fan_deg: float = _num(180.0, gt=0.0, le=360.0)
    range_m: float = _num(20.0, gt=0.0)
    noise_m: float = _num(0.1, ge=0.0)
    dropout: float = field(default=0.02, metadata=_unit())


@dataclass(frozen=True)
class SensorsSpec:
    camera: CameraSpec = field(default_factory=CameraSpec)
    position: PositionSpec = field(default_factory=PositionSpec)
    sonar: SonarSpec = field(default_factory=SonarSpec)


@dataclass(frozen=True)
class EffectorSpec:
    """``[effectors.speed]`` / ``[effectors.turn_rate]``; the ranges come from the boat."""

    rate_hz: float = _num(10.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    jitter_ms: float = _num(0.0, ge=0.0)


@dataclass(frozen=True)
class EffectorsSpec:
    speed: EffectorSpec = field(default_factory=lambda: EffectorSpec(rate_hz=10.0))
    turn_rate: EffectorSpec = field(default_factory=lambda: EffectorSpec(rate_hz=20.0))


@dataclass(frozen=True)
class CruiseSpec:
    rate_hz: float = _num(2.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    lifetime_s: float = _num(1.5, ge=0.001, le=MAX_LIFETIME_S)
    latency_ms: float = _num(0.0, ge=0.0, le=MAX_LATENCY_MS)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    enabled: bool = True
    priority: float = _num(10.0, ge=0.0)
    speed_mps: float = _num(2.0, ge=0.0)


@dataclass(frozen=True)
class TrackBuoySpec:
    rate_hz: float = _num(5.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    lifetime_s: float = _num(0.6, ge=0.001, le=MAX_LIFETIME_S)
    latency_ms: float = _num(0.0, ge=0.0, le=MAX_LATENCY_MS)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    enabled: bool = True
    priority: float = _num(30.0, ge=0.0)
    gain: float = _num(1.5, gt=0.0)
    side_offset_m: float = _num(1.5, ge=0.0)
    reached_m: float = _num(3.0, gt=0.0)
    acquire_m: float = _num(32.0, gt=0.0)
    memory_s: float = _num(10.0, ge=0.0)


@dataclass(frozen=True)
class AvoidSpec:
    rate_hz: float = _num(10.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    lifetime_s: float = _num(0.3, ge=0.001, le=MAX_LIFETIME_S)
    latency_ms: float = _num(0.0, ge=0.0, le=MAX_LATENCY_MS)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    enabled: bool = True
    safe_m: float = _num(10.0, gt=0.0)
    imminent_m: float = _num(2.5, gt=0.0)
    side_weight: float = _num(0.6, gt=0.0, le=1.0)
    priority_low: float = _num(5.0, ge=0.0)
    priority_high: float = _num(80.0, ge=0.0)
    min_speed_mps: float = _num(0.8, ge=0.0)


@dataclass(frozen=True)
class WanderSpec:
    rate_hz: float = _num(1.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    lifetime_s: float = _num(2.5, ge=0.001, le=MAX_LIFETIME_S)
    latency_ms: float = _num(0.0, ge=0.0, le=MAX_LATENCY_MS)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    enabled: bool = True
    turn_dps: float = _num(12.0, ge=0.0)
    speed_mps: float = _num(1.0, ge=0.0)


@dataclass(frozen=True)
class DockBehaviorSpec:
    rate_hz: float = _num(2.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    lifetime_s: float = _num(1.2, ge=0.001, le=MAX_LIFETIME_S)
    latency_ms: float = _num(0.0, ge=0.0, le=MAX_LATENCY_MS)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    enabled: bool = True
    priority: float = _num(60.0, ge=0.0)
    engage_m: float = _num(30.0, gt=0.0)
    final_m: float = _num(8.0, ge=0.0)
    gain: float = _num(1.5, gt=0.0)
    approach_gain: float = _num(0.25, gt=0.0)
    stop_m: float = _num(0.5, ge=0.0)
    memory_s: float = _num(3.0, ge=0.0)


@dataclass(frozen=True)
class KeepInCanalSpec:
    rate_hz: float = _num(4.0, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    lifetime_s: float = _num(0.5, ge=0.001, le=MAX_LIFETIME_S)
    latency_ms: float = _num(0.0, ge=0.0, le=MAX_LATENCY_MS)
    phase_ms: float = _num(0.0, ge=0.0, le=MAX_PHASE_MS)
    enabled: bool = True
    margin_m: float = _num(6.0, gt=0.0)
    lookahead_s: float = _num(2.0, ge=0.0)
    priority_high: float = _num(50.0, ge=0.0)
    gain: float = _num(1.5, gt=0.0)


@dataclass(frozen=True)
class BehaviorsSpec:
    track_buoy: TrackBuoySpec = field(default_factory=TrackBuoySpec)
    avoid_obstacle: AvoidSpec = field(default_factory=AvoidSpec)
    wander: WanderSpec = field(default_factory=WanderSpec)
    dock: DockBehaviorSpec = field(default_factory=DockBehaviorSpec)
    cruise: CruiseSpec = field(default_factory=CruiseSpec)
    keep_in_canal: KeepInCanalSpec = field(default_factory=KeepInCanalSpec)


@dataclass(frozen=True)
class Config:
    """A whole scenario file, validated."""

    scenario: MetaSpec = field(default_factory=MetaSpec)
    world: WorldSpec = field(default_factory=WorldSpec)
    boat: BoatSpec = field(default_factory=BoatSpec)
    sensors: SensorsSpec = field(default_factory=SensorsSpec)
    effectors: EffectorsSpec = field(default_factory=EffectorsSpec)
    behaviors: BehaviorsSpec = field(default_factory=BehaviorsSpec)


# --------------------------------------------------------------------------- the scenario


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario: its source ``text`` (recorded in logs) and the validated config."""

    name: str
    text: str
    source: str
    config: Config

    @property
    def seed(self) -> int:
        return self.config.scenario.seed

    @property
    def duration_ns(self) -> int:
        return seconds(self.config.scenario.duration_s)

    @property
    def policy(self) -> str:
        return self.config.scenario.policy

    @property
    def p_max(self) -> float:
        return self.config.scenario.p_max

    @property
    def physics_period_ns(self) -> int:
        return hz(self.config.scenario.physics_hz)


def scenario_names() -> list[str]:
    """The built-in scenarios, by name."""
    folder = resources.files(__package__).joinpath("scenarios")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_scenario(spec: str) -> Scenario:
    """Load a built-in scenario by name (see :func:`scenario_names`) or a ``.toml`` file."""
    if spec in scenario_names():
        res = resources.files(__package__).joinpath("scenarios", f"{spec}.toml")
        return parse_scenario(res.read_text(encoding="utf-8"), source=f"{spec}.toml")
    path = Path(spec)
    if path.exists() and not path.is_file():
        raise ConfigError(f"{spec}: not a regular file (a directory, a FIFO or a device?)")
    if not path.is_file():
        names = ", ".join(scenario_names())
        raise ConfigError(
            f"no scenario {spec!r}: not a built-in ({names}) and not a file"
            if not spec.endswith(".toml")
            else f"{spec}: no such scenario file"
        )
    try:
        if path.stat().st_size > MAX_SCENARIO_BYTES:
            raise ConfigError(
                f"{spec}: {path.stat().st_size} bytes; a scenario file is at most "
                f"{MAX_SCENARIO_BYTES} bytes"
            )
        text = path.read_text(encoding="utf-8-sig")  # a UTF-8 BOM is accepted
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{spec}: cannot read: {err}") from err
    return parse_scenario(text, source=spec)


def parse_scenario(text: str, *, source: str = "<scenario>") -> Scenario:
    """Validate scenario TOML ``text``; ``source`` names it in error messages (a log's
    recorded scenario text goes through here to re-simulate a run)."""
    if len(text) > MAX_SCENARIO_BYTES:
        raise ConfigError(f"{source}: a scenario is at most {MAX_SCENARIO_BYTES} bytes")
    try:
        data = tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: invalid TOML: {err}") from err
    try:
        config = _build(Config, data, "")
        _check(config)
    except _BadKeyError as bad:
        raise ConfigError(f"{source}: {bad}") from None
    return Scenario(config.scenario.name, text, source, config)


# --------------------------------------------------------------------------- validation


class _BadKeyError(Exception):
    """One problem, as ``key: message``; becomes a ConfigError with the file name."""


def _key(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _build(cls: type[Any], table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise _BadKeyError(f"{where}: expected a table, got {_tname(table)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            raise _BadKeyError(f"unknown key {_key(where, key)!r}")
    values: dict[str, Any] = {}
    for name, f in fields.items():
        key = _key(where, name)
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise _BadKeyError(f"{key}: missing (required)")
            continue
        values[name] = _value(hints[name], table[name], key, f.metadata)
    return cls(**values)


def _value(tp: Any, raw: Any, key: str, bound: Any) -> Any:
    if dataclasses.is_dataclass(tp):
        return _build(typing.cast(type, tp), raw, key)
    origin = typing.get_origin(tp)
    if origin is tuple:
        (item,) = typing.get_args(tp)[:1]
        if not isinstance(raw, list):
            raise _BadKeyError(f"{key}: expected an array of tables, got {_tname(raw)}")
        if len(raw) > MAX_ITEMS:
            raise _BadKeyError(f"{key}: {len(raw)} entries, at most {MAX_ITEMS}")
        return tuple(_build(item, x, f"{key}[{i}]") for i, x in enumerate(raw))
    if tp is bool:
        if not isinstance(raw, bool):
            raise _BadKeyError(f"{key}: expected true or false, got {_tname(raw)} {raw!r}")
        return raw
    if tp is str:
        if not isinstance(raw, str):
            raise _BadKeyError(f"{key}: expected a string, got {_tname(raw)} {raw!r}")
        return raw
    if tp is int:
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise _BadKeyError(f"{key}: expected an integer, got {_tname(raw)} {raw!r}")
        _int_bounds(raw, key, bound)
        return raw
    if tp is float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise _BadKeyError(f"{key}: expected a number, got {_tname(raw)} {raw!r}")
        try:
            x = float(raw)
        except OverflowError:
            raise _BadKeyError(f"{key}: must be within +-{MAX_NUMBER:g}, got {raw:.3g}") from None
        if not math.isfinite(x):
            raise _BadKeyError(f"{key}: must be finite, got {raw!r}")
        _bounds(x, key, bound)
        if "le" not in bound and not -MAX_NUMBER <= x <= MAX_NUMBER:
            raise _BadKeyError(f"{key}: must be within +-{MAX_NUMBER:g}, got {x:g}")
        return x
    raise AssertionError(f"schema type {tp!r} not handled")  # pragma: no cover


def _bounds(x: float, key: str, bound: Any) -> None:
    if "gt" in bound and not x > bound["gt"]:
        raise _BadKeyError(f"{key}: must be > {bound['gt']:g}, got {x:g}")
    if "ge" in bound and not x >= bound["ge"]:
        raise _BadKeyError(f"{key}: must be >= {bound['ge']:g}, got {x:g}")
    if "le" in bound and not x <= bound["le"]:
        raise _BadKeyError(f"{key}: must be <= {bound['le']:g}, got {x:g}")


def _int_bounds(x: int, key: str, bound: Any) -> None:
    """Integer bounds compared exactly (an int beyond a float's range included)."""
    if "ge" in bound and not x >= bound["ge"]:
        raise _BadKeyError(f"{key}: must be >= {bound['ge']:g}, got {x:.6g}")
    if "le" in bound and not x <= bound["le"]:
        raise _BadKeyError(f"{key}: must be <= {bound['le']:g}, got {x:.6g}")


def _tname(x: Any) -> str:
    return {
        bool: "boolean",
        int: "integer",
        float: "number",
        str: "string",
        list: "array",
        dict: "table",
    }.get(type(x), type(x).__name__)


def check_run_length(c: Config, duration_s: float, what: str = "scenario.duration_s") -> None:
    """Refuse a run length out of bounds or one whose estimated messages exceed
    ``MAX_MESSAGES`` (:class:`ConfigError` naming ``what``)."""
    if not 0.0 < duration_s <= MAX_DURATION_S:
        raise ConfigError(f"{what}: must be in (0, {MAX_DURATION_S:g}] s, got {duration_s:g}")
    n = estimated_messages(c, duration_s)
    if n > MAX_MESSAGES:
        raise ConfigError(
            f"{what}: {duration_s:g} s at these rates is about {n:.3g} messages, more than "
            f"{MAX_MESSAGES:.0e}; shorten the run or lower the rates"
        )


def estimated_messages(c: Config, duration_s: float) -> float:
    """About how many messages a run of ``duration_s`` records: every component at its rate
    (a behavior's votes on both effectors) and three world messages per snapshot."""
    rate = sum(getattr(c.sensors, f.name).rate_hz for f in dataclasses.fields(c.sensors))
    rate += sum(getattr(c.effectors, f.name).rate_hz for f in dataclasses.fields(c.effectors))
    rate += 2 * sum(getattr(c.behaviors, f.name).rate_hz for f in dataclasses.fields(c.behaviors))
    return float(duration_s * (rate + 3 * c.scenario.snapshot_hz))


def _check(c: Config) -> None:
    """Checks across keys: things inside the canal, names, rates vs jitter, the policy."""
    w = c.world
    length, width = w.length_m, w.width_m

    def inside(what: str, key: str, x: float, y: float, r: float) -> None:
        if not r < y < width - r:
            raise _BadKeyError(f"{key}: {what} at y={y:g} is outside the canal (0..{width:g})")
        if not 0.0 <= x <= length:
            raise _BadKeyError(f"{key}: {what} at x={x:g} is outside the canal (0..{length:g})")

    if not w.buoys:
        raise _BadKeyError("world.buoys: at least one buoy is required")
    for i, b in enumerate(w.buoys):
        inside("buoy", f"world.buoys[{i}]", b.x, b.y, 0.0)
        if b.color not in BUOY_COLORS:
            raise _BadKeyError(
                f"world.buoys[{i}].color: must be one of {', '.join(BUOY_COLORS)}, got {b.color!r}"
            )
    names: set[str] = set()
    for i, o in enumerate(w.obstacles):
        key = f"world.obstacles[{i}]"
        if not NAME_RE.match(o.name):
            raise _BadKeyError(f"{key}.name: {o.name!r} must match [a-z][a-z0-9_]*")
        if o.name in names:
            raise _BadKeyError(f"{key}.name: duplicate obstacle name {o.name!r}")
        names.add(o.name)
        inside("obstacle", key, o.x, o.y, o.radius)
        if o.radius * 2 >= width:
            raise _BadKeyError(f"{key}.radius: {o.radius:g} m blocks the whole canal")
    inside("dock", "world.dock", w.dock.x, w.dock.y, 0.0)
    inside("start", "world.start", w.start.x, w.start.y, c.boat.radius_m)
    boat = c.boat
    if boat.full_steer_speed_mps <= boat.min_steer_speed_mps:
        raise _BadKeyError(
            f"boat.full_steer_speed_mps: must be > min_steer_speed_mps "
            f"({boat.min_steer_speed_mps:g}), got {boat.full_steer_speed_mps:g}"
        )
    if w.start.speed_mps > boat.max_speed_mps:
        raise _BadKeyError(
            f"world.start.speed_mps: must be <= boat.max_speed_mps ({boat.max_speed_mps:g})"
        )
    groups: list[tuple[str, Any]] = [
        ("sensors", c.sensors),
        ("effectors", c.effectors),
        ("behaviors", c.behaviors),
    ]
    for group, spec in groups:
        for f in dataclasses.fields(spec):
            comp = getattr(spec, f.name)
            period_ms = 1000.0 / comp.rate_hz
            key = f"{group}.{f.name}"
            if hz(comp.rate_hz) < 1:
                raise _BadKeyError(f"{key}.rate_hz: {comp.rate_hz:g} Hz is too fast")
            jitter = getattr(comp, "jitter_ms", 0.0)
            if jitter >= period_ms:
                raise _BadKeyError(f"{key}.jitter_ms: must be < the period ({period_ms:g} ms)")
    try:
        check_run_length(c, c.scenario.duration_s)
    except ConfigError as err:
        raise _BadKeyError(str(err)) from None
    p_max = c.scenario.p_max
    bh = c.behaviors
    prios: list[tuple[str, float]] = [
        ("behaviors.cruise.priority", bh.cruise.priority),
        ("behaviors.track_buoy.priority", bh.track_buoy.priority),
        ("behaviors.avoid_obstacle.priority_low", bh.avoid_obstacle.priority_low),
        ("behaviors.avoid_obstacle.priority_high", bh.avoid_obstacle.priority_high),
        ("behaviors.dock.priority", bh.dock.priority),
        ("behaviors.keep_in_canal.priority_high", bh.keep_in_canal.priority_high),
    ]
    for key, p in prios:
        if p > p_max:
            raise _BadKeyError(f"{key}: {p:g} is above scenario.p_max ({p_max:g})")
    av = bh.avoid_obstacle
    if av.imminent_m >= av.safe_m:
        raise _BadKeyError(
            f"behaviors.avoid_obstacle.imminent_m: must be < safe_m ({av.safe_m:g}), "
            f"got {av.imminent_m:g}"
        )
    if av.priority_low > av.priority_high:
        raise _BadKeyError("behaviors.avoid_obstacle.priority_low: must be <= priority_high")
    if c.sensors.sonar.range_m < av.safe_m:
        raise _BadKeyError(
            f"sensors.sonar.range_m: {c.sensors.sonar.range_m:g} m is shorter than "
            f"behaviors.avoid_obstacle.safe_m ({av.safe_m:g})"
        )
    if not NAME_RE.match(c.scenario.name):
        raise _BadKeyError(f"scenario.name: {c.scenario.name!r} must match [a-z][a-z0-9_]*")
    try:
        get_policy(c.scenario.policy)
    except BBSError as err:
        raise _BadKeyError(f"scenario.policy: {err}") from None
