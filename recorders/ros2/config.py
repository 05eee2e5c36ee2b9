"""The twist_mux YAML configuration: ``topics`` (the inputs) and ``locks``.

Accepted forms, as twist_mux reads them:

- ROS 2 parameters, ``<node>: {ros__parameters: {topics: {...}, locks: {...}}}`` (any node
  name, ``/**`` included, at any namespace depth), or the same without the nesting
  (``topics:`` at the top); each input a mapping ``name: {topic, timeout, priority}``;
- ROS 1 lists, ``topics: [{name, topic, timeout, priority}, ...]``.

**Configuration order** (twist_mux breaks priority ties by it) is the order in which the mux
lists its handles: in ROS 1, the list order; in ROS 2, the order of rclcpp's
``list_parameters`` prefixes, which walks the parameter names sorted as strings, so inputs
come in the byte order of ``<name>.<field>``, not in the order the YAML file gives them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import MuxConfigError

PRIORITY_MAX = 255  # twist_mux clamps priorities to [0, 255]


@dataclass(frozen=True, slots=True)
class MuxTopic:
    """One input or lock of the mux, as configured (``timeout_ns`` as rclcpp converts the
    double seconds: truncated toward zero; ``priority`` clamped to [0, 255])."""

    name: str
    topic: str
    timeout_s: float
    timeout_ns: int
    priority: int


@dataclass(frozen=True, slots=True)
class MuxConfig:
    """A twist_mux configuration: inputs and locks, each in the mux's configuration order."""

    inputs: tuple[MuxTopic, ...]
    locks: tuple[MuxTopic, ...]
    form: str  # "ros2" (mappings) or "ros1" (lists)
    source: str = ""


def load_config(path: str | Path) -> MuxConfig:
    """Read and check a twist_mux YAML file (:class:`MuxConfigError` naming what is wrong)."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    p = Path(path)
    try:
        text = p.read_text()
    except UnicodeDecodeError as err:
        raise MuxConfigError(f"{p}: not a YAML text file") from err
    try:
        data = YAML(typ="safe", pure=True).load(text)
    except YAMLError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise MuxConfigError(f"{p}: not valid YAML: {first}") from err
    return parse_config(data, str(p))


def parse_config(data: Any, source: str = "config") -> MuxConfig:
    """A :class:`MuxConfig` from loaded YAML data."""
    params = _parameters(data)
    if params is None or "topics" not in params:
        raise MuxConfigError(
            f"{source}: no 'topics' (a twist_mux config lists its inputs under 'topics', "
            "optionally inside <node>: ros__parameters:)"
        )
    raw_topics, raw_locks = params["topics"], params.get("locks")
    form = "ros1" if isinstance(raw_topics, list) else "ros2"
    inputs = _entries(raw_topics, "topics", source)
    if not inputs:
        raise MuxConfigError(f"{source}: 'topics' lists no input")
    locks = _entries(raw_locks, "locks", source) if raw_locks is not None else ()
    return MuxConfig(inputs, locks, form, source)


def _parameters(data: Any) -> Mapping[str, Any] | None:
    """The mapping holding ``topics``: the top level, or the first ``ros__parameters`` that
    has it (a node named ``twist_mux`` first)."""
    if not isinstance(data, Mapping):
        return None
    if "topics" in data:
        return data
    found: list[tuple[str, Mapping[str, Any]]] = []

    def walk(node: Mapping[str, Any], depth: int) -> None:
        for key, value in node.items():
            if not isinstance(value, Mapping):
                continue
            rp = value.get("ros__parameters")
            if isinstance(rp, Mapping) and "topics" in rp:
                found.append((str(key), rp))
            elif depth < 4:
                walk(value, depth + 1)

    walk(data, 0)
    if not found:
        return None
    found.sort(key=lambda kv: kv[0].rstrip("/").rsplit("/", 1)[-1] != "twist_mux")
    return found[0][1]


def _entries(raw: Any, section: str, source: str) -> tuple[MuxTopic, ...]:
    if isinstance(raw, list):  # ROS 1: a list of {name, topic, timeout, priority}
        items = []
        for i, entry in enumerate(raw):
            if not isinstance(entry, Mapping) or not isinstance(entry.get("name"), str):
                raise MuxConfigError(f"{source}: {section}[{i}] needs a 'name'")
            items.append((str(entry["name"]), entry))
    elif isinstance(raw, Mapping):  # ROS 2: name -> {topic, timeout, priority}
        items = [(str(k), v) for k, v in raw.items()]
        for name, entry in items:
            if not isinstance(entry, Mapping):
                raise MuxConfigError(f"{source}: {section}.{name} is not a mapping")
        # rclcpp lists parameter prefixes in the sorted order of the full parameter names
        first = {name: min(f"{name}.{k}" for k in entry) if entry else name
                 for name, entry in items}  # fmt: skip
        items.sort(key=lambda kv: first[kv[0]])
    else:
        raise MuxConfigError(f"{source}: '{section}' must be a mapping (ROS 2) or a list (ROS 1)")
    names = [n for n, _ in items]
    if len(set(names)) != len(names):
        raise MuxConfigError(f"{source}: '{section}' names an entry twice")
    return tuple(_entry(name, entry, f"{source}: {section}.{name}") for name, entry in items)


def _entry(name: str, entry: Mapping[str, Any], where: str) -> MuxTopic:
    for key in ("topic", "timeout", "priority"):
        if key not in entry:
            raise MuxConfigError(f"{where}: no '{key}' (twist_mux would not start)")
    topic = entry["topic"]
    if not isinstance(topic, str) or not topic.strip():
        raise MuxConfigError(f"{where}.topic must be a topic name, got {topic!r}")
    timeout = entry["timeout"]
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) or math.isnan(timeout):
        raise MuxConfigError(f"{where}.timeout must be a number of seconds, got {timeout!r}")
    if not math.isfinite(timeout):
        raise MuxConfigError(f"{where}.timeout must be finite, got {timeout!r}")
    priority = entry["priority"]
    if isinstance(priority, bool) or not isinstance(priority, int):
        raise MuxConfigError(f"{where}.priority must be an integer, got {priority!r}")
    seconds = float(timeout)
    # rclcpp::Duration(std::chrono::duration<double>): nanoseconds truncated toward zero
    timeout_ns = int(seconds * 1e9)
    return MuxTopic(name, topic.strip(), seconds, timeout_ns, min(max(priority, 0), PRIORITY_MAX))


_BAD = re.compile(r"[^a-z0-9_]+")


def legal_name(raw: str, prefix: str = "x") -> str:
    """``raw`` as a component name (``[a-z][a-z0-9_]*``): lower case, other characters as
    ``_``, ``prefix_`` in front when it does not start with a letter."""
    name = _BAD.sub("_", raw.lower()).strip("_") or prefix
    return name if name[0].isalpha() else f"{prefix}_{name}"


def unique_names(raws: list[str], prefix: str, taken: set[str]) -> list[str]:
    """Legal, distinct names for ``raws`` (``_2``, ``_3``... on clashes, also with
    ``taken``, which is updated)."""
    out = []
    for raw in raws:
        base = legal_name(raw, prefix)
        name, k = base, 2
        while name in taken:
            name, k = f"{base}_{k}", k + 1
        taken.add(name)
        out.append(name)
    return out


def resolve_topic(topic: str, namespace: str = "/") -> str:
    """A relative topic name (``nav_vel``) in ``namespace``, as the node resolves it."""
    if topic.startswith("/"):
        return topic
    ns = "/" + namespace.strip("/")
    return (ns.rstrip("/") + "/" + topic.lstrip("~/")) if ns != "/" else "/" + topic.lstrip("~/")
