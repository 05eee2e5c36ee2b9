"""A run in columns: the one in-memory shape every reader produces and every analysis uses.

The MCAP reader (``recorders.reader``) and :func:`from_memory` (for tests and the Python API)
both produce a :class:`RunLog`. Frames are polars, with the fixed schemas below; votes are
sorted by ``(arrival_ns, seq)``, outputs by ``t_ns`` (effectors in agent order within a tick).

It lives in the core, below the replayer and the analyzers, so that they take a typed log;
the file format that fills it lives above, in ``recorders``. The agent description is parsed
once, into :class:`SensorSpec`, :class:`BehaviorSpec` and :class:`EffectorSpec` records
(:attr:`RunConfig.sensors` and friends); nothing else picks the agent JSON apart.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import polars as pl

from .errors import BBSError, LogError
from .fusion import Idle
from .sinks import MemorySink, RunInfo
from .worlds import DEFAULT_WORLD, get_world

FORMAT_VERSION = "1"

VOTE_SCHEMA: dict[str, Any] = {
    "effector": pl.Utf8,
    "behavior": pl.Utf8,
    "arrival_ns": pl.Int64,
    "cast_ns": pl.Int64,
    "value": pl.Float64,
    "priority": pl.Float64,
    "lifetime_ns": pl.Int64,
    "seq": pl.Int64,
}
OUTPUT_SCHEMA: dict[str, Any] = {
    "effector": pl.Utf8,
    "t_ns": pl.Int64,
    "value": pl.Float64,
    "mode": pl.Utf8,  # FUSED, OVERRIDE, FALLBACK, IDLE
    "n_live": pl.Int64,
    "winner": pl.Utf8,  # null unless mode is OVERRIDE (or a policy names one)
    "clamped": pl.Boolean,
}
EVENT_SCHEMA: dict[str, Any] = {
    "t_ns": pl.Int64,
    "kind": pl.Utf8,
    "component": pl.Utf8,
    "detail": pl.Utf8,
}

_METADATA_KEYS = (
    "format_version", "package_version", "policy", "p_max", "supersede", "seed", "scenario",
    "agent", "duration_ns", "clock", "start_ns",
)  # fmt: skip


def nulls_for_non_finite(obj: Any) -> Any:
    """``obj`` with every non-finite float as ``None`` (JSON has no NaN/inf): how the
    command line's JSON and the HTML page's embedded JSON write them (the log's metadata
    writes them as strings instead: :func:`strict_json`)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): nulls_for_non_finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [nulls_for_non_finite(v) for v in obj]
    return obj


def strict_json(obj: Any, default: Any = None) -> str:
    """JSON that any parser reads: the non-finite floats JSON lacks (an effector's default
    range is infinite) are written as the strings ``"inf"``, ``"-inf"``, ``"nan"``, which
    ``float()`` reads back (docs/log-format.md)."""

    def clean(o: Any) -> Any:
        if isinstance(o, float) and not math.isfinite(o):
            return "nan" if math.isnan(o) else ("inf" if o > 0 else "-inf")
        if isinstance(o, Mapping):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, list | tuple):
            return [clean(v) for v in o]
        if default is not None and not isinstance(o, str | int | float | bool | type(None)):
            return clean(default(o))
        return o

    return json.dumps(clean(obj), sort_keys=True, allow_nan=False)


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """A sensor of the logged agent: its schedule and declared fields (name to type)."""

    name: str
    period_ns: int = 0
    phase_ns: int = 0
    jitter_ns: int = 0
    fields: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class BehaviorSpec:
    """A behavior of the logged agent: its schedule, the sensors it reads, its latency and
    what happens when it faults."""

    name: str
    period_ns: int = 0
    phase_ns: int = 0
    jitter_ns: int = 0
    sensors: tuple[str, ...] = ()
    latency_ns: int = 0
    on_fault: str = "disable"
    enabled: bool = True
    #: tie-break rank for policies that break priority ties by configuration order (lower
    #: first); ``None`` when the agent declares none
    rank: int | None = None


#: an effector's ``trigger``: ticks at its period, or on each instant a vote arrives
TRIGGERS = ("period", "arrival")


@dataclass(frozen=True, slots=True)
class EffectorSpec:
    """An effector of the logged agent: its range, idle rule and schedule.

    ``trigger`` is ``"period"`` (ticks every ``period_ns``) or ``"arrival"`` (event-driven:
    no period, ticks at each instant a vote arrives, and outputs nothing when its policy is
    idle). ``sensors`` are the sensors its policy reads (``FuseContext.readings``)."""

    name: str
    lo: float = -math.inf
    hi: float = math.inf
    idle: Idle = field(default_factory=Idle.hold)
    period_ns: int = 0
    phase_ns: int = 0
    jitter_ns: int = 0
    trigger: str = "period"
    sensors: tuple[str, ...] = ()

    @property
    def event_driven(self) -> bool:
        return self.trigger == "arrival"


ComponentSpec = SensorSpec | BehaviorSpec | EffectorSpec


def parse_components(agent: Mapping[str, Any], source: str = "log") -> list[ComponentSpec]:
    """The agent JSON's ``components``, typed; unknown kinds are skipped (an open set) and
    a malformed entry is a :class:`LogError` naming the component and the field."""
    comps = agent.get("components")
    if not isinstance(comps, list):
        raise LogError(f"{source}: metadata bbs.run.agent has no 'components' list")
    out: list[ComponentSpec] = []
    for i, c in enumerate(comps):
        if not isinstance(c, Mapping):
            raise LogError(f"{source}: bbs.run.agent.components[{i}] is not an object")
        name = c.get("name")
        if not isinstance(name, str):
            raise LogError(f"{source}: bbs.run.agent.components[{i}].name is {name!r}")
        where = f"{source}: bbs.run.agent component {name!r}"

        def num(key: str, conv: Any, default: Any, c: Mapping[str, Any] = c, w: str = where) -> Any:
            raw = c.get(key, default)
            if raw is None:
                raise LogError(f"{w}: {key} is null (write a number; an unbounded side of a "
                               'range is "-inf" or "inf")')  # fmt: skip
            try:
                if isinstance(raw, bool):
                    raise TypeError
                return conv(raw)
            except (TypeError, ValueError, OverflowError) as err:
                raise LogError(f"{w}: {key} is not a number: {raw!r}") from err

        sched = {
            "period_ns": num("period_ns", int, 0),
            "phase_ns": num("phase_ns", int, 0),
            "jitter_ns": num("jitter_ns", int, 0),
        }
        kind = c.get("kind")
        if kind == "sensor":
            fields = c.get("fields", {})
            if not isinstance(fields, Mapping):
                raise LogError(f"{where}: fields is not an object")
            out.append(SensorSpec(name, **sched, fields={str(k): str(v) for k, v in
                                                        fields.items()}))  # fmt: skip
        elif kind == "behavior":
            sensors = c.get("sensors", [])
            out.append(BehaviorSpec(
                name, **sched,
                sensors=tuple(str(x) for x in sensors) if isinstance(sensors, list) else (),
                latency_ns=num("latency_ns", int, 0),
                on_fault=str(c.get("on_fault", "disable")),
                enabled=bool(c.get("enabled", True)),
                rank=None if c.get("rank") is None else num("rank", int, 0),
            ))  # fmt: skip
        elif kind == "effector":
            try:
                idle = Idle.from_json(c.get("idle", {"rule": "hold", "value": 0.0}))
            except (BBSError, TypeError, ValueError) as err:
                raise LogError(f"{where}: idle {c.get('idle')!r} is not "
                               "{'rule': 'hold'|'fixed', 'value': x}") from err  # fmt: skip
            trigger = c.get("trigger", "period")
            if trigger not in TRIGGERS:
                raise LogError(f"{where}: trigger must be 'period' or 'arrival', got {trigger!r}")
            sensors = c.get("sensors", [])
            if not isinstance(sensors, list):
                raise LogError(f"{where}: sensors is not a list")
            lo, hi = num("lo", float, -math.inf), num("hi", float, math.inf)
            if not lo <= hi:  # also false for NaN
                raise LogError(f"{where}: lo {lo} and hi {hi} are not a range (lo <= hi)")
            out.append(EffectorSpec(name, lo, hi, idle, **sched, trigger=str(trigger),
                                    sensors=tuple(str(x) for x in sensors)))  # fmt: skip
    return out


@dataclass(frozen=True)
class RunConfig:
    """The ``bbs.run`` metadata record, typed. ``agent`` is the agent JSON (design §3)."""

    format_version: str
    package_version: str
    policy: str
    p_max: float
    supersede: bool
    seed: int
    scenario: str
    agent: Mapping[str, Any]
    duration_ns: int
    clock: str = "sim"
    start_ns: int = 0
    #: the agent's components, typed (parsed from ``agent`` once)
    specs: tuple[ComponentSpec, ...] = field(default=(), compare=False, repr=False)

    def __post_init__(self) -> None:
        if not self.specs:
            object.__setattr__(self, "specs", tuple(parse_components(self.agent)))

    @property
    def sensors(self) -> dict[str, SensorSpec]:
        return {c.name: c for c in self.specs if isinstance(c, SensorSpec)}

    @property
    def behaviors(self) -> dict[str, BehaviorSpec]:
        return {c.name: c for c in self.specs if isinstance(c, BehaviorSpec)}

    @property
    def effectors(self) -> dict[str, EffectorSpec]:
        return {c.name: c for c in self.specs if isinstance(c, EffectorSpec)}

    @classmethod
    def from_run_info(cls, info: RunInfo) -> RunConfig:
        return cls(
            format_version=FORMAT_VERSION,
            package_version=info.package_version,
            policy=info.policy,
            p_max=info.p_max,
            supersede=info.supersede,
            seed=info.seed,
            scenario=info.scenario,
            agent=info.agent,
            duration_ns=info.duration_ns,
            clock=info.clock,
            start_ns=info.start_ns,
        )

    def to_metadata(self) -> dict[str, str]:
        """String values for the MCAP metadata record ``bbs.run``."""
        return {
            "format_version": self.format_version,
            "package_version": self.package_version,
            "policy": self.policy,
            "p_max": repr(float(self.p_max)),
            "supersede": "true" if self.supersede else "false",
            "seed": str(self.seed),
            "scenario": self.scenario,
            "agent": strict_json(self.agent),
            "duration_ns": str(self.duration_ns),
            "clock": self.clock,
            "start_ns": str(self.start_ns),
        }

    @classmethod
    def from_metadata(cls, md: Mapping[str, str], source: str = "log") -> RunConfig:
        """Parse ``bbs.run``; a missing or malformed key is a :class:`LogError` naming it."""

        def get(key: str, default: str | None = None) -> str:
            if key in md:
                return md[key]
            if default is not None:
                return default
            raise LogError(f"{source}: metadata bbs.run has no {key!r}")

        def conv(key: str, fn: Any, default: str | None = None) -> Any:
            raw = get(key, default)
            try:
                return fn(raw)
            except (ValueError, TypeError, json.JSONDecodeError) as err:
                raise LogError(
                    f"{source}: metadata bbs.run.{key} is malformed: {raw[:60]!r}"
                ) from err

        supersede = get("supersede", "true").lower()
        if supersede not in ("true", "false"):
            raise LogError(f"{source}: metadata bbs.run.supersede must be true/false")
        agent = conv("agent", json.loads)
        if not isinstance(agent, dict):
            raise LogError(f"{source}: metadata bbs.run.agent has no 'components' list")
        specs = tuple(parse_components(agent, source))
        return cls(
            format_version=get("format_version"),
            package_version=get("package_version", "unknown"),
            policy=get("policy", "weighted"),
            p_max=conv("p_max", float, "100.0"),
            supersede=supersede == "true",
            seed=conv("seed", int, "0"),
            scenario=get("scenario", ""),
            agent=agent,
            duration_ns=conv("duration_ns", int, "0"),
            clock=get("clock", "sim"),
            start_ns=conv("start_ns", int, "0"),
            specs=specs,
        )

    def effector_names(self) -> list[str]:
        return list(self.effectors)

    @property
    def policy_config(self) -> dict[str, dict[str, Any]]:
        """The agent's ``policy_config``: per policy name, the parameters it reads from
        ``FuseContext.config`` (empty for a log that declares none)."""
        raw = self.agent.get("policy_config", {})
        if not isinstance(raw, Mapping):
            return {}
        return {str(k): dict(v) for k, v in raw.items() if isinstance(v, Mapping)}

    def ranks(self) -> dict[str, int]:
        """The behaviors' declared tie-break ranks (those that declare one)."""
        return {b.name: b.rank for b in self.behaviors.values() if b.rank is not None}

    def behavior_names(self) -> list[str]:
        return list(self.behaviors)

    def rates_hz(self) -> dict[str, float]:
        """Each component's configured rate (components with a period only)."""
        return {c.name: 1e9 / c.period_ns for c in self.specs if c.period_ns > 0}

    def longest_period_ns(self) -> int:
        return max((c.period_ns for c in self.specs), default=0)


@dataclass(frozen=True, slots=True)
class Problem:
    """One way a log breaks the contract (docs/log-format.md), counted, with its first
    example: ``check`` is its short name (``vote_priority``, ``chunk_crc``, ...)."""

    check: str
    count: int
    example: str

    def __str__(self) -> str:
        return f"{self.check}: {self.count} x, first: {self.example}"


@dataclass
class RunLog:
    """Everything a log holds, in columns.

    ``world`` holds the world's ground-truth tables by name, as its codec
    (:mod:`bbs_replay.worlds`) builds them; the canal world's are ``boat`` (t_ns, x, y,
    heading, speed, yaw_rate[, buoys_passed]) and ``movers`` (t_ns, name, x, y, radius),
    also given as the fields ``boat`` and ``movers`` (either fills the other).
    ``recovered`` is true when the file's writer died and only its complete chunks were
    read; ``recovery_note`` then says how much was recovered.
    ``damage`` names what was skipped because it was damaged (a chunk whose CRC fails,
    with its topics, time span and message count); ``problems`` lists the ways the log breaks
    the contract (``bbs doctor``).
    """

    config: RunConfig
    votes: pl.DataFrame
    outputs: pl.DataFrame
    events: pl.DataFrame
    readings: dict[str, pl.DataFrame] = field(default_factory=dict)
    geometry: dict[str, Any] | None = None
    boat: pl.DataFrame | None = None
    mission: dict[str, Any] | None = None
    recovered: bool = False
    recovery_note: str = ""
    path: str | None = None
    movers: pl.DataFrame | None = None
    world: dict[str, pl.DataFrame] = field(default_factory=dict)
    damage: list[str] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in ("boat", "movers"):
            table = getattr(self, name)
            if table is not None:
                self.world.setdefault(name, table)
            elif name in self.world:
                setattr(self, name, self.world[name])

    @property
    def start_ns(self) -> int:
        return self.config.start_ns

    @property
    def end_ns(self) -> int:
        """The last event time in the log (tick, arrival or reading)."""
        ends = [
            int(df[col].max())  # type: ignore[arg-type]
            for df, col in ((self.outputs, "t_ns"), (self.votes, "arrival_ns"))
            if df.height
        ]
        return max(ends, default=self.config.start_ns)


def votes_frame(rows: Mapping[str, list[Any]]) -> pl.DataFrame:
    return pl.DataFrame(rows, schema=VOTE_SCHEMA).sort(["arrival_ns", "seq"])


def outputs_frame(rows: Mapping[str, list[Any]]) -> pl.DataFrame:
    return pl.DataFrame(rows, schema=OUTPUT_SCHEMA).sort("t_ns", maintain_order=True)


def events_frame(rows: Mapping[str, list[Any]]) -> pl.DataFrame:
    return pl.DataFrame(rows, schema=EVENT_SCHEMA).sort("t_ns", maintain_order=True)


def from_memory(
    sink: MemorySink, geometry: dict[str, Any] | None = None, world: str = DEFAULT_WORLD
) -> RunLog:
    """Columns from an in-memory sink: the same shape the MCAP reader returns.
    ``geometry`` is the world's static ground truth (``world.geometry()``), if any;
    ``world`` names the codec that turns the sink's snapshots into tables."""
    if sink.run is None:
        raise LogError("the memory sink saw no run")
    v = sink.votes
    votes = votes_frame({
        "effector": [x.effector for x in v],
        "behavior": [x.behavior for x in v],
        "arrival_ns": [x.arrival_ns for x in v],
        "cast_ns": [x.cast_ns for x in v],
        "value": [x.value for x in v],
        "priority": [x.priority for x in v],
        "lifetime_ns": [x.lifetime_ns for x in v],
        "seq": [x.seq for x in v],
    })  # fmt: skip
    o = sink.outputs
    outputs = outputs_frame({
        "effector": [x.effector for x in o],
        "t_ns": [x.t_ns for x in o],
        "value": [x.value for x in o],
        "mode": [x.mode.name for x in o],
        "n_live": [x.n_live for x in o],
        "winner": [x.winner for x in o],
        "clamped": [x.clamped for x in o],
    })  # fmt: skip
    e = sink.events
    events = events_frame({
        "t_ns": [x.t_ns for x in e],
        "kind": [x.kind for x in e],
        "component": [x.component for x in e],
        "detail": [x.detail for x in e],
    })  # fmt: skip
    by_sensor: dict[str, list[Any]] = {}
    for r in sink.readings:
        by_sensor.setdefault(r.sensor, []).append(r)
    readings = {
        name: pl.DataFrame([{"t_ns": r.t_ns, **r.data} for r in rs])
        for name, rs in by_sensor.items()
    }
    summary = sink.summary
    return RunLog(
        config=RunConfig.from_run_info(sink.run),
        votes=votes,
        outputs=outputs,
        events=events,
        readings=readings,
        geometry=geometry,
        world=get_world(world).tables_from_snapshots(sink.worlds),
        mission=dict(summary.mission) if summary is not None and summary.mission else None,
    )
