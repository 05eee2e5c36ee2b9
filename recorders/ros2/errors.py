"""The errors of the ROS 2 bag bridge: a bag that cannot be read or does not fit, and a
twist_mux configuration that twist_mux itself would refuse. Both are one-line user errors."""

from __future__ import annotations

from bbs_replay.errors import ConfigError, LogError


class BagError(LogError):
    """A bag is missing, not a ROS bag, unreadable, or a topic has the wrong message type."""


class MuxConfigError(ConfigError):
    """A twist_mux YAML configuration is malformed (no ``topics``, a field missing or of the
    wrong type)."""
