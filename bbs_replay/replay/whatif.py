"""What-if changes to a logged vote stream, applied before re-fusing it.

Library errors name the change's field and value (``drop``, ``set_priority``, ...); the
command line maps :class:`WhatIfError` to its own flags.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import polars as pl

from ..errors import ConfigError
from ..timeutil import MAX_NS

#: the largest factor a what-if scales by, and the longest latency it adds (one day)
MAX_FACTOR = 1e6
MAX_LATENCY_NS = 86_400 * 10**9


class WhatIfError(ConfigError):
    """A what-if change names a behavior the log lacks or has a value out of range.
    ``field`` is the :class:`WhatIf` field, ``subject`` what it was given (``b`` or
    ``b=value``), ``problem`` what is wrong."""

    def __init__(self, field: str, subject: str, problem: str) -> None:
        self.field, self.subject, self.problem = field, subject, problem
        super().__init__(f"what-if {field}{' ' + subject if subject else ''}: {problem}")



@dataclass(frozen=True)
class WhatIf:
    """Changes to the logged vote stream before re-fusing it.

    ``scale_lifetime`` and ``add_latency_ns`` take a behavior name or ``"*"`` for all.
    Priorities that a change pushes past ``p_max`` saturate at it; lowering ``p_max`` keeps
    the votes that were at the old ``p_max`` overrides.
    """

    drop: tuple[str, ...] = ()
    set_priority: Mapping[str, float] = field(default_factory=dict)
    scale_priority: Mapping[str, float] = field(default_factory=dict)
    scale_lifetime: Mapping[str, float] = field(default_factory=dict)
    add_latency_ns: Mapping[str, int] = field(default_factory=dict)
    p_max: float | None = None
    supersede: bool | None = None

    def is_empty(self) -> bool:
        return self == WhatIf()

    def describe(self) -> list[str]:
        out = [f"drop {b}" for b in self.drop]
        out += [f"set priority of {b} to {p:g}" for b, p in self.set_priority.items()]
        out += [f"scale priority of {b} by {f:g}" for b, f in self.scale_priority.items()]
        out += [f"scale lifetime of {_who(b)} by {f:g}" for b, f in self.scale_lifetime.items()]
        out += [
            f"add {ns / 1e6:g} ms latency to {_who(b)}" for b, ns in self.add_latency_ns.items()
        ]
        if self.p_max is not None:
            out.append(f"p_max {self.p_max:g}")
        if self.supersede is not None:
            out.append("supersede " + ("on" if self.supersede else "off"))
        return out

    def check(self, behaviors: Iterable[str], p_max: float) -> None:
        """Refuse a change naming a behavior the log lacks, or a value out of range
        (:class:`WhatIfError`)."""
        known = set(behaviors)
        names = [("drop", b) for b in self.drop]
        names += [("set_priority", b) for b in self.set_priority]
        names += [("scale_priority", b) for b in self.scale_priority]
        names += [("scale_lifetime", b) for b in self.scale_lifetime if b != "*"]
        names += [("add_latency_ns", b) for b in self.add_latency_ns if b != "*"]
        for fld, b in names:
            if b not in known:
                listing = ", ".join(sorted(known)) or "none"
                raise WhatIfError(fld, "", f"the log has no behavior {b!r} (it has: {listing})")
        new_p_max = self.p_max if self.p_max is not None else p_max
        if self.p_max is not None and not (0 < self.p_max < math.inf):
            raise WhatIfError("p_max", "", f"must be a finite number > 0, got {self.p_max}")
        for b, p in self.set_priority.items():
            if not 0.0 <= p <= new_p_max:
                raise WhatIfError("set_priority", f"{b}={p}", f"must be in [0, {new_p_max:g}]")
        for b, f in self.scale_priority.items():
            if not 0.0 <= f <= MAX_FACTOR:
                raise WhatIfError("scale_priority", f"{b}={f}",
                                  f"factor must be in [0, {MAX_FACTOR:g}]")  # fmt: skip
        for b, f in self.scale_lifetime.items():
            if not 0.0 < f <= MAX_FACTOR:
                raise WhatIfError("scale_lifetime", f"{b}={f}",
                                  f"factor must be in (0, {MAX_FACTOR:g}]")  # fmt: skip
        for b, ns in self.add_latency_ns.items():
            if not 0 <= ns <= MAX_LATENCY_NS:
                raise WhatIfError("add_latency_ns", b, f"latency must be in [0, 1 day], got "
                                  f"{ns / 1e9:g} s")  # fmt: skip

    def apply(self, votes: pl.DataFrame, p_max: float) -> pl.DataFrame:
        """The changed vote stream, sorted by ``(arrival_ns, seq)`` again."""
        df = votes
        if self.drop:
            df = df.filter(~pl.col("behavior").is_in(list(self.drop)))
        if self.p_max is not None or self.scale_priority or self.set_priority:
            new_p_max = self.p_max if self.p_max is not None else p_max
            prio = pl.col("priority")
            if self.p_max is not None:
                prio = pl.when(prio == p_max).then(pl.lit(new_p_max)).otherwise(prio)
            for b, f in self.scale_priority.items():
                prio = pl.when(pl.col("behavior") == b).then(prio * f).otherwise(prio)
            for b, p in self.set_priority.items():
                prio = pl.when(pl.col("behavior") == b).then(pl.lit(float(p))).otherwise(prio)
            df = df.with_columns(prio.clip(0.0, new_p_max).alias("priority"))
        if self.scale_lifetime:
            life = pl.col("lifetime_ns").cast(pl.Float64)
            for b, f in self.scale_lifetime.items():
                cond = pl.lit(True) if b == "*" else pl.col("behavior") == b
                life = pl.when(cond).then(life * f).otherwise(life)
            life = life.round().clip(1.0, float(MAX_NS))  # what the log can hold
            df = df.with_columns(life.cast(pl.Int64).alias("lifetime_ns"))
        if self.add_latency_ns:
            arr = pl.col("arrival_ns")
            for b, ns in self.add_latency_ns.items():
                cond = pl.lit(True) if b == "*" else pl.col("behavior") == b
                arr = pl.when(cond).then(arr + ns).otherwise(arr)
            df = df.with_columns(arr.alias("arrival_ns")).sort(["arrival_ns", "seq"])
        return df


def _who(b: str) -> str:
    return "every behavior" if b == "*" else b

