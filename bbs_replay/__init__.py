"""bbs-replay: run, record, replay and analyze behavior-based robots.

The runtime API in one import::

    from bbs_replay import Agent, Sensor, Behavior, Effector, Ballot, MemorySink, hz, seconds
"""

from typing import TYPE_CHECKING, Any

from ._version import __version__

if TYPE_CHECKING:
    from .agent import Agent, World
    from .components import Behavior, Component, Effector, Sensor
    from .errors import BBSError, ConfigError, LogError, PolicyError, VoteError
    from .fusion import FuseContext, Fusion, Idle, LiveSet
    from .policies import Attribution, Policy, available, get_policy, policy, register
    from .records import EffectorOutput, Event, EventKind, Mode, Reading
    from .sinks import BaseSink, MemorySink, RunInfo, RunSummary, Sink
    from .timeutil import NS_PER_S, hz, millis, seconds, to_seconds
    from .vote import Ballot, Vote, check_ballot

# Names are imported when first used, so that ``import bbs_replay`` (and the ``bbs`` command's
# entry point, ``bbs_replay._entry``) starts in milliseconds and a Ctrl-C during the slow
# imports (numpy, polars) is caught by the entry point rather than printed as a traceback.
_LAZY = {
    "Agent": "agent",
    "World": "agent",
    "Behavior": "components",
    "Component": "components",
    "Effector": "components",
    "Sensor": "components",
    "BBSError": "errors",
    "ConfigError": "errors",
    "LogError": "errors",
    "PolicyError": "errors",
    "VoteError": "errors",
    "FuseContext": "fusion",
    "Fusion": "fusion",
    "Idle": "fusion",
    "LiveSet": "fusion",
    "Attribution": "policies",
    "Policy": "policies",
    "available": "policies",
    "get_policy": "policies",
    "policy": "policies",
    "register": "policies",
    "EffectorOutput": "records",
    "Event": "records",
    "EventKind": "records",
    "Mode": "records",
    "Reading": "records",
    "BaseSink": "sinks",
    "MemorySink": "sinks",
    "RunInfo": "sinks",
    "RunSummary": "sinks",
    "Sink": "sinks",
    "NS_PER_S": "timeutil",
    "hz": "timeutil",
    "millis": "timeutil",
    "seconds": "timeutil",
    "to_seconds": "timeutil",
    "Ballot": "vote",
    "Vote": "vote",
    "check_ballot": "vote",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'bbs_replay' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


__all__ = [
    "NS_PER_S",
    "Agent",
    "Attribution",
    "BBSError",
    "Ballot",
    "BaseSink",
    "Behavior",
    "Component",
    "ConfigError",
    "Effector",
    "EffectorOutput",
    "Event",
    "EventKind",
    "FuseContext",
    "Fusion",
    "Idle",
    "LiveSet",
    "LogError",
    "MemorySink",
    "Mode",
    "Policy",
    "PolicyError",
    "Reading",
    "RunInfo",
    "RunSummary",
    "Sensor",
    "Sink",
    "Vote",
    "VoteError",
    "World",
    "__version__",
    "available",
    "check_ballot",
    "get_policy",
    "hz",
    "millis",
    "policy",
    "register",
    "seconds",
    "to_seconds",
]
