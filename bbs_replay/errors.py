"""One error hierarchy for the whole toolkit.

Library code raises these; the command line turns them into one clear line on stderr and a
non-zero exit. Anything else that escapes is a bug, not a user's mistake.
"""

from __future__ import annotations


class BBSError(Exception):
    """Base of every error a user can cause (bad config, bad file, bad option)."""


class ConfigError(BBSError):
    """An agent, component or scenario configuration is invalid."""


class VoteError(BBSError):
    """A vote breaks the rules of design §2 (finite value, priority range, lifetime > 0)."""

    def __init__(self, behavior: str, field: str, problem: str) -> None:
        self.behavior = behavior
        self.field = field
        self.problem = problem
        super().__init__(f"vote from behavior {behavior!r} refused: {field} {problem}")


class PolicyError(BBSError):
    """A fusion policy is unknown, does not load, or misbehaves."""


class LogError(BBSError):
    """A log file is missing, unreadable, not MCAP, or not a bbs log."""


class WriteError(BBSError):
    """An output file cannot be written (a full disk, a write error): names the file and the
    cause."""

    def __init__(self, path: object, err: BaseException) -> None:
        self.path = str(path)
        cause = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        self.cause = cause or type(err).__name__
        super().__init__(f"{self.path}: cannot write: {self.cause}")
