"""bbs-replay: run, record, replay and analyze behavior-based robots.

The runtime API in one import::

    from bbs_replay import Agent, Sensor, Behavior, Effector, Ballot, MemorySink, hz, seconds
"""

from ._version import __version__
from .agent import Agent, World
from .components import Behavior, Component, Effector, Sensor
from .errors import BBSError, ConfigError, LogError, PolicyError, VoteError
from .fusion import FuseContext, Fusion, Idle, LiveSet
from .policies import Attribution, Policy, available, get_policy, policy, register
from .records import EffectorOutput, Event, EventKind, Mode, Reading
from .sinks import BaseSink, MemorySink, RunInfo, RunSummary, Sink
from .timeutil import NS_PER_S, hz, millis, seconds, to_seconds
from .vote import Ballot, Vote, check_ballot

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
