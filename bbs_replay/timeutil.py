"""Integer-nanosecond time helpers.

Every time and duration inside the runtime is an ``int`` number of nanoseconds (design §2);
these helpers convert from human units at the edges only.
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000
NS_PER_MS = 1_000_000
#: the largest time or duration the runtime accepts (2**62 ns, about 146 years): any sum of
#: two of them (a Unix-epoch arrival plus a lifetime) still fits the log's int64
MAX_NS = 2**62


def seconds(s: float) -> int:
    """Seconds to integer nanoseconds (rounded to the nearest ns)."""
    return round(s * NS_PER_S)


def millis(ms: float) -> int:
    """Milliseconds to integer nanoseconds."""
    return round(ms * NS_PER_MS)


def hz(rate: float) -> int:
    """A rate in hertz to its period in integer nanoseconds."""
    if not rate > 0:
        raise ValueError(f"rate must be > 0 Hz, got {rate}")
    return round(NS_PER_S / rate)


def to_seconds(ns: int) -> float:
    """Integer nanoseconds to float seconds, for display only."""
    return ns / NS_PER_S
