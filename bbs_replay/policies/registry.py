"""The policy registry: built-ins, installed entry points, and a user's ``module:function``.

Names in a log are data (design §5): a policy named by a log's metadata is resolved with
:func:`logged_policy`, among the registered and installed policies only; a ``module:function``
is imported only by :func:`get_policy`, which the user's own command line or API call reaches.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import importlib.util
import math
import os
import re
import sys
import warnings
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType
from typing import Any, TypeVar

from ..errors import BBSError, ConfigError, PolicyError
from ..fusion import NAME_RE
from .base import LiveRule, Param, Policy

ENTRY_POINT_GROUP = "bbs_replay.policies"
F = TypeVar("F", bound=Callable[..., Any])

_REGISTRY: dict[str, Policy] = {}


def register(policy: Policy) -> Policy:
    """Add ``policy`` to the registry (names follow ``[a-z][a-z0-9_]*``)."""
    if not NAME_RE.match(policy.name):
        raise ConfigError(f"policy name {policy.name!r} must match [a-z][a-z0-9_]*")
    _REGISTRY[policy.name] = policy
    return policy


def policy(
    name: str,
    summary: str,
    *,
    live_rule: LiveRule = "lifetime",
    supersede: bool | None = None,
    attribution: Any = None,
    batch: Any = None,
    walk: Any = None,
) -> Callable[[F], F]:
    """Decorator form of :func:`register`."""

    def deco(fn: F) -> F:
        register(Policy(name, fn, summary, live_rule=live_rule, supersede=supersede,
                        attribution=attribution, batch=batch, walk=walk))  # fmt: skip
        return fn

    return deco


def available() -> list[Policy]:
    """Built-in and entry-point policies, by name. A plugin that does not load is a warning
    naming it, never hidden silently, and never hides the others."""
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            try:
                _REGISTRY[ep.name] = _as_policy(ep.name, ep.load())
            except Exception as err:
                warnings.warn(f"policy plugin {ep.name!r} does not load: {err}", stacklevel=2)
    return [_REGISTRY[k] for k in sorted(_REGISTRY)]


def logged_policy(name: str, *, trust: bool = False) -> Policy:
    """The policy a log names, resolved among the built-ins and installed entry points only:
    a log never makes this package import a module. ``trust=True`` (the user's explicit
    choice, e.g. ``--trust-log-policy``) also allows a ``module:function``."""
    if ":" in name and not trust and not _is_configured(name):
        raise PolicyError(
            f"the log names policy {name!r}, a module:function; a log's names are never "
            "imported (name it with --policy to run it, or pass --trust-log-policy)"
        )
    return get_policy(name)


def get_policy(spec: str) -> Policy:
    """Resolve a policy by registry name, entry point name, or ``module:function`` (which
    imports the module: call it with a name the user gave, never with one from a log)."""
    if spec in _REGISTRY:
        return _REGISTRY[spec]
    if _is_configured(spec):
        base, _, text = spec.partition(":")
        return configured(_REGISTRY[base], text)
    if ":" in spec:
        return _as_policy(spec, user_object(spec, PolicyError, f"policy {spec!r}"))
    for ep in entry_points(group=ENTRY_POINT_GROUP, name=spec):
        try:
            return _as_policy(spec, ep.load())
        except Exception as err:
            raise PolicyError(f"policy {spec!r}: entry point does not load: {err}") from err
    close = difflib.get_close_matches(spec, list(_REGISTRY), n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    known = ", ".join(sorted(_REGISTRY))
    raise PolicyError(f"unknown policy {spec!r} ({hint}known: {known}; or use module:function)")


def _is_configured(spec: str) -> bool:
    """``NAME:KEY=VALUE,...`` with a registered NAME: a policy with parameters (a
    ``module:function`` never has ``=`` after its colon)."""
    base, sep, text = spec.partition(":")
    return bool(sep) and base in _REGISTRY and "=" in text


def configured(base: Policy, text: str) -> Policy:
    """``base`` with the parameters ``KEY=VALUE,...`` of ``text``; its name is canonical
    (``decay:tau=0.2s``), so every output that names the policy records its values."""
    if base.configure is None or not base.params:
        raise PolicyError(f"policy {base.name!r} takes no parameters (got {text!r})")
    known = {p.key: p for p in base.params}
    values: dict[str, float | int] = {p.key: p.default for p in base.params}
    for item in text.split(","):
        key, eq, raw = item.strip().partition("=")
        if not eq or key not in known:
            listing = ", ".join(known)
            raise PolicyError(
                f"policy {base.name!r}: {item.strip()!r} is not KEY=VALUE with KEY one of {listing}"
            )
        values[key] = _param_value(base.name, known[key], raw.strip())
    policy = base.configure(values)
    name = f"{base.name}:" + ",".join(
        f"{p.key}={format_param(p, values[p.key])}" for p in base.params
    )
    return dataclasses.replace(policy, name=name, settings=values)


def format_param(p: Param, value: float | int) -> str:
    """A parameter value as the canonical name writes it (``0.2s``, ``0.05``)."""
    return f"{value / 1e9:g}s" if p.kind == "duration" else f"{value:g}"


_UNITS = {"ns": 1, "us": 1_000, "ms": 1_000_000, "s": 1_000_000_000, "min": 60_000_000_000}
_NUM_RE = re.compile(r"([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?|[-+]?\.\d+(?:[eE][-+]?\d+)?)"
                     r"(ns|us|ms|s|min)?\Z")  # fmt: skip


def _param_value(policy: str, p: Param, raw: str) -> float | int:
    m = _NUM_RE.match(raw)
    if not m or (m.group(2) and p.kind != "duration"):
        unit = " with a unit (e.g. 200ms, 0.2s)" if p.kind == "duration" else ""
        raise PolicyError(f"policy {policy!r}: {p.key}={raw!r} is not a number{unit}")
    x = float(m.group(1))
    value: float | int = x
    if p.kind == "duration":
        scaled = x * _UNITS[m.group(2) or "s"]
        value = round(scaled) if math.isfinite(scaled) else scaled
    if not (math.isfinite(float(value)) and p.lo < value <= p.hi):
        raise PolicyError(
            f"policy {policy!r}: {p.key}={raw!r} must be > {format_param(p, p.lo)} and "
            f"<= {format_param(p, p.hi)}"
        )
    return value


def user_object(spec: str, error: type[BBSError], label: str) -> object:
    """The object a user names as ``MODULE:NAME`` (the module found as
    :func:`import_user_module` says); ``error(label: ...)`` when it cannot be had. A module
    that raises, even ``SystemExit``, is that error, never the end of the command."""
    mod_name, _, attr = spec.rpartition(":")
    try:
        module = import_user_module(mod_name)
    except KeyboardInterrupt:
        raise
    except BaseException as err:
        raise error(f"{label}: cannot import module {mod_name!r}: {err}") from err
    try:
        return getattr(module, attr)
    except AttributeError as err:
        raise error(f"{label}: module {mod_name!r} has no {attr!r}") from err


def import_user_module(mod_name: str) -> ModuleType:
    """Import the module of a user's ``module:function``: a path to a ``.py`` file is loaded
    from that file; a dotted name is looked up in the current directory first, then on
    ``sys.path`` (so ``--policy mypolicies:loudest`` finds ``./mypolicies.py`` whatever
    directory the ``bbs`` script lives in). Also used by ``bbs run MODULE:FACTORY``. Call it
    with a name the user gave, never with one read from a log."""
    if mod_name.endswith(".py") or os.sep in mod_name:
        path = Path(mod_name)
        if not path.is_file():
            raise FileNotFoundError(f"no file {mod_name}")
        name = f"bbs_user_module_{path.stem}"
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise ImportError(f"{mod_name} is not a Python module")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        return module
    cwd = os.getcwd()
    added = cwd not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        return importlib.import_module(mod_name)
    finally:
        if added:
            sys.path.remove(cwd)


def _as_policy(name: str, obj: object) -> Policy:
    if isinstance(obj, Policy):
        return obj
    if callable(obj):
        doc = (getattr(obj, "__doc__", None) or "user policy").strip().splitlines()[0]
        return Policy(name, obj, doc)
    raise PolicyError(f"policy {name!r} is neither a Policy nor a function")
