"""Preparation: a log's votes as numpy columns, after what-if changes, grouped per effector
and behavior, with each effector's logged tick times. Every engine and analyzer starts from a
:class:`Prepared` log, prepared once."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from itertools import repeat
from typing import Any

import numpy as np
import polars as pl

from ..errors import ConfigError
from ..policies.batch import SlotTable
from ..records import Reading
from ..runlog import EffectorSpec, RunLog
from ..vote import Vote
from .whatif import WhatIf

#: ``prepare(..., ticks=...)``: the logged tick times, each arrival instant, or a period (ns)
Ticks = str | int


@dataclass(frozen=True)
class EffectorEnv:
    """What a policy may read at a replayed tick besides the votes (the extra fields of
    :class:`~bbs_replay.fusion.FuseContext`): whether the effector is event-driven (then the
    tick's ``trigger`` is the latest vote arriving at exactly its time), the readings of the
    sensors it reads (each in time order), the log's ``policy_config`` and the behaviors'
    tie-break ranks."""

    event_driven: bool = False
    readings: Mapping[str, Sequence[Reading]] = field(default_factory=dict)
    config: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    ranks: Mapping[str, int] = field(default_factory=dict)


def effector_env(log: RunLog, spec: EffectorSpec) -> EffectorEnv:
    """The :class:`EffectorEnv` of one effector of ``log``."""
    readings: dict[str, list[Reading]] = {}
    for name in spec.sensors:
        df = log.readings.get(name)
        rows = [] if df is None else df.sort("t_ns", maintain_order=True).to_dicts()
        readings[name] = [
            Reading(name, int(r.pop("t_ns")), r) for r in rows
        ]
    return EffectorEnv(spec.event_driven, readings, log.config.policy_config,
                       log.config.ranks())  # fmt: skip


def tick_times(choice: Ticks, logged: np.ndarray, votes: VoteArrays, rows: np.ndarray,
               start_ns: int, end_ns: int) -> np.ndarray:  # fmt: skip
    """The ticks to replay one effector at: ``"logged"`` (its logged ticks), ``"arrivals"``
    (each distinct arrival time of its votes) or a period in ns (from the log's start to its
    end, inclusive: the later of the last vote or output and ``start_ns + duration_ns``)."""
    if choice == "logged":
        return logged
    if choice == "arrivals":
        return np.unique(votes.arrival_ns[rows]).astype(np.int64)
    if isinstance(choice, int) and not isinstance(choice, bool) and choice > 0:
        return np.arange(start_ns, end_ns + 1, choice, dtype=np.int64)
    raise ConfigError(f"ticks must be 'logged', 'arrivals' or a period > 0 ns, got {choice!r}")


@dataclass
class VoteArrays:
    """One effector's votes as numpy columns, sorted by ``(arrival_ns, seq)``;
    ``behavior`` holds codes into ``names`` (sorted, so code order is summation order)."""

    effector: str
    names: list[str]
    behavior: np.ndarray
    value: np.ndarray
    priority: np.ndarray
    lifetime_ns: np.ndarray
    cast_ns: np.ndarray
    arrival_ns: np.ndarray
    seq: np.ndarray

    def __len__(self) -> int:
        return len(self.value)

    @classmethod
    def from_frame(
        cls, df: pl.DataFrame, effector: str = "", behaviors: Iterable[str] = ()
    ) -> VoteArrays:
        names, codes = names_and_codes(df["behavior"], behaviors)
        return cls(
            effector,
            names,
            codes,
            df["value"].to_numpy(),
            df["priority"].to_numpy(),
            df["lifetime_ns"].to_numpy(),
            df["cast_ns"].to_numpy(),
            df["arrival_ns"].to_numpy(),
            df["seq"].to_numpy(),
        )

    def take(self, rows: np.ndarray, effector: str) -> VoteArrays:
        return VoteArrays(
            effector, self.names, self.behavior[rows], self.value[rows], self.priority[rows],
            self.lifetime_ns[rows], self.cast_ns[rows], self.arrival_ns[rows], self.seq[rows],
        )  # fmt: skip

    def to_votes(self) -> list[Vote]:
        """The rows as :class:`Vote` objects, equal to ``Vote(...)`` built one by one.

        Why a hand-written path: the per-tick engines build up to a million of them; here
        each is one tuple of its fields (zipped from the columns in C) made a ``Vote`` by
        ``tuple.__new__``, in C loops (``map``), without ``Vote.__new__``'s Python call."""
        n = len(self)
        if not n:
            return []
        names = np.array(self.names, dtype=object)
        cols = (names[self.behavior].tolist(), [self.effector] * n, self.value.tolist(),
                self.priority.tolist(), self.lifetime_ns.tolist(), self.cast_ns.tolist(),
                self.arrival_ns.tolist(), self.seq.tolist())  # fmt: skip
        return list(map(tuple.__new__, repeat(Vote, n), zip(*cols, strict=True)))


def codes_of(col: pl.Series, names: list[str]) -> np.ndarray:
    """Integer codes of a string column into ``names`` (an Enum cast: no Python loop)."""
    if not names:
        return np.zeros(0, dtype=np.int64)
    return col.cast(pl.Enum(names)).to_physical().to_numpy().astype(np.int64)


#: from this many rows :func:`group_rows` runs compiled (``prepkernel.py``; numba's import
#: and cache lookup are not worth it below)
COMPILED_ROWS = 65_536


def group_rows(codes: np.ndarray, n_names: int) -> dict[int, np.ndarray]:
    """Row indices per code, each in the original row order, for the codes present.
    One stable sort instead of a pass per code: a compiled counting sort for big inputs
    (the same order, see ``prepkernel.py``), else numpy's stable (radix) argsort."""
    if len(codes) >= COMPILED_ROWS:
        from .prepkernel import counting_order

        counts = np.zeros(max(n_names, 1), dtype=np.int64)
        order = np.empty(len(codes), dtype=np.int64)
        if counting_order(np.ascontiguousarray(codes, dtype=np.int64), counts, order):
            return _groups(order, counts[:n_names], n_names)
    return group_rows_numpy(codes, n_names)


def group_rows_numpy(codes: np.ndarray, n_names: int) -> dict[int, np.ndarray]:
    """:func:`group_rows` by numpy's stable argsort (the form the compiled pass replaces)."""
    order = np.argsort(codes.astype(np.int16 if n_names < 2**15 else np.int64), kind="stable")
    # (numpy sorts small integers stably by radix: linear time)
    counts = np.bincount(codes, minlength=n_names)
    return _groups(order, counts, n_names)


def _groups(order: np.ndarray, counts: np.ndarray, n_names: int) -> dict[int, np.ndarray]:
    bounds = np.concatenate(([0], np.cumsum(counts)))
    return {c: order[bounds[c] : bounds[c + 1]] for c in range(n_names) if counts[c]}


def names_and_codes(col: pl.Series, expected: Iterable[str]) -> tuple[list[str], np.ndarray]:
    """Sorted distinct names of ``col`` and its codes; tries the names the log's
    configuration declares first (cheap), and finds the distinct values only if some
    value is not among them."""
    names = sorted(set(expected))
    if names:
        try:
            return names, codes_of(col, names)
        except pl.exceptions.InvalidOperationError:
            pass
    names = sorted(col.unique().to_list())
    return names, codes_of(col, names)



def slot_table(
    votes: VoteArrays, groups: Mapping[int, np.ndarray], ticks: np.ndarray, effector: str,
    rows: np.ndarray | None = None,
) -> SlotTable:
    """Each behavior's latest arrived vote at every tick, and whether it is live (one
    compiled pass over the ticks). ``groups`` maps behavior codes, in increasing (= name)
    order, to their rows; ``rows``, if given, are all of them in increasing order (as
    :meth:`Prepared.rows_of` keeps them: no sort here)."""
    from ..policies import kernels

    n = len(ticks)
    behaviors = [votes.names[c] for c in groups]
    nb = len(behaviors)
    val = np.zeros((nb, n))
    pri = np.zeros((nb, n))
    arr = np.zeros((nb, n), dtype=np.int64)
    src = np.zeros((nb, n), dtype=np.int64)
    live = np.zeros((nb, n), dtype=bool)
    lut = np.zeros(max(1, len(votes.names)), dtype=np.int64)
    lut[list(groups)] = np.arange(nb)
    sel = (np.sort(np.concatenate([np.zeros(0, np.int64), *groups.values()])) if rows is None
           else np.ascontiguousarray(rows, dtype=np.int64))  # fmt: skip
    kernels.slot_fill(np.ascontiguousarray(ticks, dtype=np.int64), sel, votes.arrival_ns,
                      votes.lifetime_ns, lut[votes.behavior], votes.value, votes.priority,
                      val, pri, arr, src, live)  # fmt: skip
    return SlotTable(effector, behaviors, ticks, val, pri, arr, live, src, votes.seq)



def rows_of(votes: VoteArrays, groups: Mapping[int, np.ndarray], effector: str) -> VoteArrays:
    """The rows of ``groups`` (behavior code -> rows), back in their original order."""
    rows = np.sort(np.concatenate([np.zeros(0, np.int64), *groups.values()]))
    return votes.take(rows, effector)



@dataclass
class Prepared:
    """A log's votes after what-if changes, grouped per effector and behavior, with each
    effector's logged tick times: what every engine and analyzer starts from."""

    arrays: VoteArrays
    groups: dict[str, dict[int, np.ndarray]]  # effector -> behavior code -> rows
    ticks: dict[str, np.ndarray]
    specs: dict[str, EffectorSpec]
    p_max: float
    supersede: bool
    env: dict[str, EffectorEnv] = field(default_factory=dict)
    #: where the ticks came from: ``"logged"``, ``"arrivals"`` or a period in ns
    tick_source: Ticks = "logged"
    #: effector -> its rows of ``arrays``, in order (the union of its groups)
    rows: dict[str, np.ndarray] = field(default_factory=dict)
    own: dict[str, VoteArrays] = field(default_factory=dict, repr=False)

    def rows_of(self, effector: str) -> np.ndarray:
        """The effector's rows of ``arrays`` in ``(arrival, seq)`` order."""
        if effector not in self.rows:
            g = self.groups[effector]
            self.rows[effector] = np.sort(np.concatenate([np.zeros(0, np.int64), *g.values()]))
        return self.rows[effector]

    def slot_table(self, effector: str) -> SlotTable:
        return slot_table(self.arrays, self.groups[effector], self.ticks[effector], effector,
                          self.rows_of(effector))  # fmt: skip

    def votes_of(self, effector: str) -> VoteArrays:
        """The effector's votes alone, in ``(arrival_ns, seq)`` order (a copy)."""
        return self.arrays.take(self.rows_of(effector), effector)

    def own_votes(self, effector: str) -> VoteArrays:
        """The effector's votes alone (a copy, made once) with behavior codes into
        :meth:`behaviors_of`, so that behavior rows match the slot table's."""
        if effector in self.own:
            return self.own[effector]
        v = self.votes_of(effector)
        lut = np.zeros(max(1, len(self.arrays.names)), dtype=np.int64)
        lut[list(self.groups[effector])] = np.arange(len(self.groups[effector]))
        own = VoteArrays(effector, self.behaviors_of(effector), lut[v.behavior], v.value,
                         v.priority, v.lifetime_ns, v.cast_ns, v.arrival_ns, v.seq)  # fmt: skip
        self.own[effector] = own
        return own

    def behaviors_of(self, effector: str) -> list[str]:
        """The behaviors that voted on ``effector``, in name (= summation) order."""
        return [self.arrays.names[c] for c in self.groups[effector]]

    def only(self, effector: str, behaviors: Iterable[str]) -> dict[int, np.ndarray]:
        """The effector's vote groups restricted to ``behaviors``, as if the others had not
        voted (leave-one-out and Shapley coalitions use it; nothing is prepared again)."""
        keep = set(behaviors)
        names = self.arrays.names
        return {c: r for c, r in self.groups[effector].items() if names[c] in keep}


def prepare(
    log: RunLog,
    what_if: WhatIf | None = None,
    effectors: Sequence[str] | None = None,
    *,
    ticks: Ticks = "logged",
) -> Prepared:
    """Apply ``what_if`` to ``log`` and group its votes, with each effector's ticks
    (:func:`tick_times`: the logged ones by default).
    Refuses a what-if naming a behavior the log lacks, or an unknown effector."""
    cfg = log.config
    what_if = what_if or WhatIf()
    if not what_if.is_empty():
        behaviors = set(cfg.behavior_names()) | set(log.votes["behavior"].unique().to_list())
        what_if.check(behaviors, cfg.p_max)
    votes = what_if.apply(log.votes, cfg.p_max)
    specs = cfg.effectors
    names = list(effectors) if effectors is not None else list(specs)
    for e in names:
        if e not in specs:
            raise ConfigError(f"the log has no effector {e!r} (it has: {', '.join(specs)})")
    if votes.height >= COMPILED_ROWS and (os.cpu_count() or 1) > 1:
        # the effector names' codes on a second thread while this one codes the behaviors'
        # (polars casts without the GIL): the casts were half of preparing a big log
        with ThreadPoolExecutor(1, thread_name_prefix="bbs-prepare") as pool:
            eff_job = pool.submit(names_and_codes, votes["effector"], specs)
            out_job = pool.submit(names_and_codes, log.outputs["effector"], specs)
            arrays = VoteArrays.from_frame(votes, "", cfg.behavior_names())
            (eff_names, eff_codes), (out_names, out_codes) = eff_job.result(), out_job.result()
    else:
        arrays = VoteArrays.from_frame(votes, "", cfg.behavior_names())
        eff_names, eff_codes = names_and_codes(votes["effector"], specs)
        out_names, out_codes = names_and_codes(log.outputs["effector"], specs)
    out_t = log.outputs["t_ns"].to_numpy()
    out_rows = group_rows(out_codes, len(out_names))
    nbeh = len(arrays.names)
    # one stable sort by (effector, behavior) gives every effector's behavior groups
    pair_rows = group_rows(eff_codes * nbeh + arrays.behavior, len(eff_names) * nbeh)
    eff_rows = group_rows(eff_codes, len(eff_names))  # each effector's rows, in order
    groups, tick_map, rows = {}, {}, {}
    start = log.start_ns
    end = max(log.end_ns, cfg.start_ns + cfg.duration_ns)  # the run's end (readings too)
    for e in names:
        code = out_names.index(e) if e in out_names else -1
        logged = out_t[out_rows[code]] if code in out_rows else out_t[:0]  # no tick: empty
        base = eff_names.index(e) * nbeh if e in eff_names else -nbeh
        groups[e] = {k - base: r for k, r in pair_rows.items() if base <= k < base + nbeh}
        code = eff_names.index(e) if e in eff_names else -1
        rows[e] = eff_rows.get(code, np.zeros(0, dtype=np.int64))
        tick_map[e] = tick_times(ticks, logged, arrays, rows[e], start, end)
    return Prepared(
        arrays,
        groups,
        tick_map,
        {e: specs[e] for e in names},
        what_if.p_max if what_if.p_max is not None else cfg.p_max,
        what_if.supersede if what_if.supersede is not None else cfg.supersede,
        {e: effector_env(log, specs[e]) for e in names},
        ticks,
        rows,
    )

