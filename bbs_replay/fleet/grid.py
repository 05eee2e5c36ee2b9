"""The grid of a sweep: seeds x policies x settings, each cell one closed-loop run.

A *setting* is a set of scenario keys with values (``behaviors.track_buoy.priority=20``);
``--set KEY=V1,V2`` sweeps one key over values and several ``--set`` give their product.
A setting is applied to the scenario's TOML data and written back as TOML text, so a run's
log carries the scenario it really ran (and re-simulates from it).

Every run has a stable ``run_id``: a hash of what decides its result (design §2: scenario,
seed, policy, package version; here also the duration and the setting), so a sweep can tell
which runs it already has, wherever they ran.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import re
import tomllib
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .._version import __version__
from ..errors import ConfigError
from ..sim import Config, Scenario, parse_scenario

MAX_RUNS = 1_000_000
_SEEDS_RE = re.compile(r"\A(\d+)(?:-(\d+))?\Z")


def parse_seeds(text: str) -> list[int]:
    """``"0-7"``, ``"3"``, ``"0,3,5-9"`` to a sorted list of distinct seeds (ranges are
    inclusive)."""
    seeds: set[int] = set()
    hint = "use e.g. 0-7, 3 or 0,3,5-9"
    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or not all(parts):
        raise ConfigError(f"--seeds {text!r}: not a seed list ({hint})")
    for part in parts:
        m = _SEEDS_RE.match(part)
        if not m:
            raise ConfigError(f"--seeds {text!r}: {part!r} is not a seed or a range ({hint})")
        lo = int(m.group(1))
        hi = lo if m.group(2) is None else int(m.group(2))
        if hi < lo:
            raise ConfigError(f"--seeds {text!r}: range {part!r} runs backwards")
        if hi - lo + 1 + len(seeds) > MAX_RUNS:
            raise ConfigError(f"--seeds {text!r}: more than {MAX_RUNS:,} seeds")
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


# --------------------------------------------------------------------------- settings


_ENTRY_RE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)\[(\d+)\]")


def _key_parts(key: str) -> list[tuple[str, int | None]]:
    """``world.buoys[2].x`` to ``[("world", None), ("buoys", 2), ("x", None)]``: a part is a
    name, or a name and the 0-based index of an entry of that list (as the scenario's own
    error messages spell it)."""
    out: list[tuple[str, int | None]] = []
    for part in key.split("."):
        m = _ENTRY_RE.fullmatch(part)
        out.append((m.group(1), int(m.group(2))) if m else (part, None))
    return out


def _field_type(key: str) -> type[Any]:
    """The schema type (int, float, bool or str) of a dotted scenario key, or a
    ConfigError naming the key and suggesting the closest ones. A list of tables (the
    buoys, the obstacles) is entered by index: ``world.buoys[2].x``."""
    cls: Any = Config
    parts = _key_parts(key)
    for i, (part, index) in enumerate(parts):
        hints = typing.get_type_hints(cls)
        fields = [f.name for f in dataclasses.fields(cls)]
        where = ".".join(key.split(".")[:i])
        if part not in hints:
            close = difflib.get_close_matches(part, fields, n=3, cutoff=0.5)
            listing = ", ".join(".".join([*key.split(".")[:i], c]) for c in close)
            hint = f" (did you mean {listing}?)" if close else ""
            known = f"{where!r} has no key {part!r}" if where else f"no table {part!r}"
            raise ConfigError(f"--set {key}: unknown scenario key: {known}{hint}")
        tp = hints[part]
        last = i == len(parts) - 1
        args = typing.get_args(tp)
        entries = (typing.get_origin(tp) is tuple and len(args) == 2 and args[1] is Ellipsis
                   and dataclasses.is_dataclass(args[0]))  # fmt: skip
        if entries != (index is not None):
            name = ".".join([*key.split(".")[:i], part])
            if entries:
                first = dataclasses.fields(args[0])[0].name
                raise ConfigError(f"--set {key}: {name} is a list; name one entry's key, "
                                  f"e.g. {name}[0].{first}")  # fmt: skip
            raise ConfigError(f"--set {key}: {name} is not a list; it takes no [index]")
        if entries:
            tp = args[0]
        if dataclasses.is_dataclass(tp):
            if last:
                raise ConfigError(f"--set {key}: is a table; name one of its keys")
            cls = tp
            continue
        if not last or tp not in (int, float, bool, str):
            raise ConfigError(f"--set {key}: only single values of tables can be swept")
        return typing.cast(type[Any], tp)
    raise ConfigError(f"--set {key}: empty key")  # pragma: no cover - split gives >= 1 part


def _typed(key: str, tp: type[Any], text: str) -> Any:
    """One ``--set`` value as the schema type of ``key``."""
    try:
        raw = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        raw = text
    ok = (
        (tp is bool and isinstance(raw, bool))
        or (tp is str and isinstance(raw, str))
        or (tp is int and isinstance(raw, int) and not isinstance(raw, bool))
        or (tp is float and isinstance(raw, int | float) and not isinstance(raw, bool))
    )
    if not ok:
        want = {bool: "true or false", str: "a string", int: "an integer", float: "a number"}[tp]
        raise ConfigError(f"--set {key}={text}: expected {want}")
    if tp is float:
        raw = float(raw)
        if not math.isfinite(raw):
            raise ConfigError(f"--set {key}={text}: must be finite")
    return raw


def parse_settings(items: Sequence[str]) -> list[tuple[str, list[Any]]]:
    """``["behaviors.x.priority=10,20"]`` to ``[("behaviors.x.priority", [10.0, 20.0])]``,
    each key checked against the scenario schema and each value typed by it."""
    out: dict[str, list[Any]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE[,VALUE...]")
        if key.startswith("scenario.") and key.split(".")[-1] in ("seed", "policy"):
            raise ConfigError(f"--set {key}: sweep it with --seeds / --policy instead")
        if key in out:
            raise ConfigError(f"--set {key}: given twice")
        tp = _field_type(key)
        texts = [v.strip() for v in values.split(",")]
        if not all(texts):
            raise ConfigError(f"--set {item!r}: an empty value")
        typed = [_typed(key, tp, v) for v in texts]
        out[key] = list(dict.fromkeys(typed))
    return list(out.items())


def _label_value(v: Any) -> str:
    text = _toml_value(v)
    return text[:-2] if isinstance(v, float) and text.endswith(".0") else text


def setting_label(setting: Mapping[str, Any]) -> str:
    """``"behaviors.track_buoy.priority=20; cruise..."``; empty for the scenario as is."""
    return "; ".join(f"{k}={_label_value(v)}" for k, v in setting.items())


def apply_setting(scenario: Scenario, setting: Mapping[str, Any]) -> Scenario:
    """The scenario with ``setting`` applied, re-validated (bounds, cross-key checks); the
    scenario itself when ``setting`` is empty, so that its text stays byte for byte."""
    if not setting:
        return scenario
    data = tomllib.loads(scenario.text)
    label = setting_label(setting)
    for key, value in setting.items():
        *tables, (last, _) = _key_parts(key)
        node = data
        for i, (name, index) in enumerate(tables):
            if index is None:
                node = node.setdefault(name, {})
                continue
            entries = node.get(name, [])
            if not index < len(entries):
                where = ".".join([*key.split(".")[:i], name])
                raise ConfigError(f"--set {key}: {where} has {len(entries)} entries in "
                                  f"{scenario.source}, so no [{index}]")  # fmt: skip
            node = entries[index]
        node[last] = value
    try:
        return parse_scenario(dump_toml(data), source=f"{scenario.source} with {label}")
    except ConfigError as err:
        raise ConfigError(f"--set {label}: {err}") from None


# --------------------------------------------------------------------------- TOML out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise ConfigError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def dump_toml(data: Mapping[str, Any], prefix: str = "") -> str:
    """TOML text for the plain data ``tomllib`` gives (tables, arrays of tables, scalars):
    enough for scenario files. ``tomllib.loads(dump_toml(d)) == d``."""
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for k, v in data.items():
        if isinstance(v, dict) or _is_table_array(v):
            tables.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
        if isinstance(v, dict):
            out += f"\n[{name}]\n" + dump_toml(v, name)
        else:
            for item in v:
                out += f"\n[[{name}]]\n" + dump_toml(item, name)
    return out


# --------------------------------------------------------------------------- runs


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One closed-loop run: all a worker needs, as plain picklable data."""

    run_id: str
    index: int
    scenario_name: str
    scenario_source: str
    scenario_text: str
    seed: int
    policy: str
    setting: tuple[tuple[str, Any], ...]
    duration_ns: int | None
    package_version: str
    log_path: str | None = None
    influence: bool = True

    @property
    def setting_label(self) -> str:
        return setting_label(dict(self.setting))


def run_id(
    scenario_text: str, seed: int, policy: str, setting: str, duration_ns: int | None
) -> str:
    key = json.dumps([__version__, scenario_text, seed, policy, setting, duration_ns])
    return hashlib.sha256(key.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Grid:
    """Seeds x policies x settings over one scenario, in a fixed order (policy, setting,
    seed): the order of the dataset and of the summary."""

    scenario: Scenario
    seeds: tuple[int, ...]
    policies: tuple[str, ...]
    settings: tuple[tuple[tuple[str, Any], ...], ...]
    duration_ns: int | None = None

    @classmethod
    def build(
        cls,
        scenario: Scenario,
        seeds: Sequence[int],
        policies: Sequence[str],
        sweeps: Sequence[tuple[str, Sequence[Any]]] = (),
        duration_ns: int | None = None,
    ) -> Grid:
        keys = [k for k, _ in sweeps]
        combos = itertools.product(*(vals for _, vals in sweeps))
        settings = tuple(tuple(zip(keys, c, strict=True)) for c in combos)
        n = len(seeds) * len(policies) * len(settings)
        if n > MAX_RUNS:
            raise ConfigError(f"the grid has {n:,} runs, more than {MAX_RUNS:,}")
        if not seeds or not policies:
            raise ConfigError("the grid is empty: give at least one seed and one policy")
        return cls(scenario, tuple(seeds), tuple(policies), settings, duration_ns)

    def scenarios(self) -> list[Scenario]:
        """The scenario under each setting, validated (a bad value fails before any run)."""
        return [apply_setting(self.scenario, dict(s)) for s in self.settings]

    def runs(self, log_dir: str | None = None, *, influence: bool = True) -> list[RunSpec]:
        out: list[RunSpec] = []
        scenarios = self.scenarios()
        for policy in self.policies:
            for setting, sc in zip(self.settings, scenarios, strict=True):
                label = setting_label(dict(setting))
                for seed in self.seeds:
                    rid = run_id(sc.text, seed, policy, label, self.duration_ns)
                    log = None
                    if log_dir is not None:
                        log = f"{log_dir}/{policy}-seed{seed}-{rid[:8]}.mcap"
                    out.append(RunSpec(
                        rid, len(out), self.scenario.name, sc.source, sc.text, seed, policy,
                        setting, self.duration_ns, __version__, log, influence,
                    ))  # fmt: skip
        return out

    def describe(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario.name,
            "scenario_source": self.scenario.source,
            "seeds": list(self.seeds),
            "policies": list(self.policies),
            "settings": [setting_label(dict(s)) for s in self.settings],
            "duration_s": None if self.duration_ns is None else self.duration_ns / 1e9,
            "runs": len(self.seeds) * len(self.policies) * len(self.settings),
            "package_version": __version__,
        }
