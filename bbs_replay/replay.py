"""The replayer: re-fuse a log's votes under another policy and compare with the live run.

Replay is **open-loop**: the logged votes were cast while the robot followed the *live*
outputs, so a replayed output says what the effector would have commanded at that instant
given those votes, not where the robot would have gone.

Two engines give the same bits:

- the **generic** engine walks the ticks of each effector, feeds a :class:`LiveSet` the votes
  that have arrived, and calls the registered policy: the very code the live effector runs;
- the **batch** engine, for ``weighted`` with supersede on (one slot per behavior), gathers a
  (ticks x behaviors) table with ``searchsorted`` and sums it column by column in behavior-name
  order, which is the scalar loop's order. numpy's own reductions (``sum``, ``min``) are not
  used for the sums: their pairwise order would change the last bits.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import polars as pl

from .errors import ConfigError, PolicyError
from .fusion import FuseContext, Fusion, LiveSet, Policy, finish, get_policy, run_policy
from .fusion import weighted as _weighted
from .records import Mode
from .runlog import EffectorSpec
from .vote import Vote

OPEN_LOOP_NOTE = (
    "replay is open-loop: the logged votes were cast while the robot followed the live "
    "outputs, so differences after the first divergence say what the effector would have "
    "commanded, not where the robot would have gone"
)

Engine = Literal["auto", "generic", "batch"]
_I64_MIN = np.iinfo(np.int64).min


@dataclass
class Replayed:
    """One effector re-fused under one policy: a row per logged tick."""

    policy: str
    effector: str
    t_ns: np.ndarray
    value: np.ndarray
    mode: np.ndarray  # int8, Mode values
    winner: list[str | None]
    n_live: np.ndarray
    clamped: np.ndarray
    errors: int = 0
    first_error: str | None = None
    engine: str = "generic"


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
        names, codes = _names_and_codes(df["behavior"], behaviors)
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
        names = self.names
        return [
            Vote(names[b], self.effector, x, p, life, cast, arr, seq)
            for b, x, p, life, cast, arr, seq in zip(
                self.behavior.tolist(),
                self.value.tolist(),
                self.priority.tolist(),
                self.lifetime_ns.tolist(),
                self.cast_ns.tolist(),
                self.arrival_ns.tolist(),
                self.seq.tolist(),
                strict=True,
            )
        ]


def _codes(col: pl.Series, names: list[str]) -> np.ndarray:
    """Integer codes of a string column into ``names`` (an Enum cast: no Python loop)."""
    if not names:
        return np.zeros(0, dtype=np.int64)
    return col.cast(pl.Enum(names)).to_physical().to_numpy().astype(np.int64)


def _groups(codes: np.ndarray, n_names: int) -> dict[int, np.ndarray]:
    """Row indices per code, each in the original row order, for the codes present.
    One stable (radix) sort instead of a pass per code."""
    order = np.argsort(codes.astype(np.int16 if n_names < 2**15 else np.int64), kind="stable")
    # (numpy sorts small integers stably by radix: linear time)
    counts = np.bincount(codes, minlength=n_names)
    bounds = np.concatenate(([0], np.cumsum(counts)))
    return {c: order[bounds[c] : bounds[c + 1]] for c in range(n_names) if counts[c]}


def _names_and_codes(col: pl.Series, expected: Iterable[str]) -> tuple[list[str], np.ndarray]:
    """Sorted distinct names of ``col`` and its codes; tries the names the log's
    configuration declares first (cheap), and finds the distinct values only if some
    value is not among them."""
    names = sorted(set(expected))
    if names:
        try:
            return names, _codes(col, names)
        except pl.exceptions.InvalidOperationError:
            pass
    names = sorted(col.unique().to_list())
    return names, _codes(col, names)


# --------------------------------------------------------------------------- what-if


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
        """Refuse a change naming a behavior the log lacks, or a value out of range."""
        known = set(behaviors)
        names = [("--drop", b) for b in self.drop]
        names += [("--set-priority", b) for b in self.set_priority]
        names += [("--scale-priority", b) for b in self.scale_priority]
        names += [("--scale-lifetime", b) for b in self.scale_lifetime if b != "*"]
        names += [("--add-latency", b) for b in self.add_latency_ns if b != "*"]
        for opt, b in names:
            if b not in known:
                listing = ", ".join(sorted(known)) or "none"
                raise ConfigError(f"{opt}: the log has no behavior {b!r} (it has: {listing})")
        new_p_max = self.p_max if self.p_max is not None else p_max
        if self.p_max is not None and not (0 < self.p_max < math.inf):
            raise ConfigError(f"--p-max must be a finite number > 0, got {self.p_max}")
        for b, p in self.set_priority.items():
            if not 0.0 <= p <= new_p_max:
                raise ConfigError(f"--set-priority {b}={p}: must be in [0, {new_p_max:g}]")
        for b, f in self.scale_priority.items():
            if not 0.0 <= f < math.inf:
                raise ConfigError(f"--scale-priority {b}={f}: factor must be finite and >= 0")
        for b, f in self.scale_lifetime.items():
            if not 0.0 < f < math.inf:
                raise ConfigError(f"--scale-lifetime {b}={f}: factor must be finite and > 0")
        for b, ns in self.add_latency_ns.items():
            if ns < 0:
                raise ConfigError(f"--add-latency {b}: latency must be >= 0, got {ns} ns")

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
            df = df.with_columns(life.round().cast(pl.Int64).clip(1, None).alias("lifetime_ns"))
        if self.add_latency_ns:
            arr = pl.col("arrival_ns")
            for b, ns in self.add_latency_ns.items():
                cond = pl.lit(True) if b == "*" else pl.col("behavior") == b
                arr = pl.when(cond).then(arr + ns).otherwise(arr)
            df = df.with_columns(arr.alias("arrival_ns")).sort(["arrival_ns", "seq"])
        return df


def _who(b: str) -> str:
    return "every behavior" if b == "*" else b


# --------------------------------------------------------------------------- engines


def replay_effector(
    votes: VoteArrays | pl.DataFrame,
    ticks: np.ndarray,
    spec: EffectorSpec,
    policy: Policy,
    *,
    p_max: float,
    supersede: bool,
    engine: Engine = "auto",
    groups: Mapping[int, np.ndarray] | None = None,
) -> Replayed:
    """Re-fuse one effector's ``votes`` (sorted by ``(arrival_ns, seq)``) at ``ticks``.

    ``groups`` (behavior code to row indices into ``votes``, rows in order) lets the caller
    pass votes of several effectors and select this one's without copying."""
    if isinstance(votes, pl.DataFrame):
        votes = VoteArrays.from_frame(votes, spec.name)
    if engine == "batch" and not batchable(policy, supersede):
        raise ConfigError(f"the batch engine does not support policy {policy.name!r} here")
    if engine == "batch" or (engine == "auto" and batchable(policy, supersede)):
        if groups is None:
            groups = _groups(votes.behavior, len(votes.names))
        return fuse_slots(slot_table(votes, groups, ticks, spec.name), spec, p_max,
                          name=policy.name)  # fmt: skip
    if groups is not None:
        votes = _rows_of(votes, groups, spec.name)
    return _generic(votes, ticks, spec, policy, p_max=p_max, supersede=policy.uses_supersede(
        supersede))  # fmt: skip


def _rows_of(votes: VoteArrays, groups: Mapping[int, np.ndarray], effector: str) -> VoteArrays:
    """The rows of ``groups`` (behavior code -> rows), back in their original order."""
    rows = np.sort(np.concatenate([np.zeros(0, np.int64), *groups.values()]))
    return votes.take(rows, effector)


def batchable(policy: Policy, supersede: bool) -> bool:
    """Whether the batch engine computes ``policy`` (``weighted`` with one slot per behavior)."""
    return (
        policy.fuse is _weighted and policy.uses_supersede(supersede)
        and policy.live_rule == "lifetime"
    )  # fmt: skip


@dataclass(frozen=True, slots=True)
class Tick:
    """One tick of the generic engine: the live set and what the effector output."""

    index: int
    t_ns: int
    live: list[Vote]
    value: float
    mode: Mode
    winner: str | None
    clamped: bool
    error: str | None


def generic_ticks(
    votes: Sequence[Vote],
    ticks: np.ndarray,
    spec: EffectorSpec,
    policy: Policy,
    *,
    p_max: float,
    supersede: bool,
) -> Iterator[Tick]:
    """Walk ``ticks`` as the live effector does: feed a :class:`LiveSet` the votes that have
    arrived (``votes`` in ``(arrival_ns, seq)`` order), call the policy, apply the idle rule
    and the clamp. A policy error makes that tick idle and is reported in ``Tick.error``."""
    live_set = LiveSet(supersede=supersede, consume_once=policy.live_rule == "consume_once")
    ctx = FuseContext(0, p_max, spec.name, spec.lo, spec.hi)
    last: float | None = None
    k, nv = 0, len(votes)
    for i, t in enumerate(ticks.tolist()):
        while k < nv and votes[k].arrival_ns <= t:
            live_set.add(votes[k])
            k += 1
        live = live_set.live(t)
        ctx.t_ns = t
        error = None
        try:
            fusion = run_policy(policy, live, ctx)
        except PolicyError as err:
            error = str(err)
            fusion = Fusion(None, Mode.IDLE)
        v, m, w, c = finish(fusion, spec.lo, spec.hi, spec.idle, last)
        last = v
        yield Tick(i, t, live, v, m, w, c, error)


def _generic(
    votes: VoteArrays,
    ticks: np.ndarray,
    spec: EffectorSpec,
    policy: Policy,
    *,
    p_max: float,
    supersede: bool,
) -> Replayed:
    n = len(ticks)
    value = np.empty(n, dtype=np.float64)
    mode = np.empty(n, dtype=np.int8)
    n_live = np.empty(n, dtype=np.int64)
    clamped = np.empty(n, dtype=bool)
    winner: list[str | None] = [None] * n
    errors, first_error = 0, None
    for tk in generic_ticks(votes.to_votes(), ticks, spec, policy, p_max=p_max,
                            supersede=supersede):  # fmt: skip
        i = tk.index
        value[i], mode[i], n_live[i], clamped[i], winner[i] = (
            tk.value, tk.mode, len(tk.live), tk.clamped, tk.winner
        )  # fmt: skip
        if tk.error is not None:
            errors += 1
            first_error = first_error or tk.error
    return Replayed(policy.name, spec.name, ticks, value, mode, winner, n_live, clamped,
                    errors, first_error, "generic")  # fmt: skip


@dataclass
class SlotTable:
    """One effector's vote slots at each tick, with one slot per behavior (supersede):
    ``value[j, i]``, ``priority[j, i]``, ``arrival[j, i]`` describe the vote behavior ``j``
    holds at tick ``i``, and ``live[j, i]`` whether it is live then. Rows are in behavior-name
    order, the summation order. The analyzers use it to re-fuse subsets of behaviors."""

    effector: str
    behaviors: list[str]
    ticks: np.ndarray
    value: np.ndarray
    priority: np.ndarray
    arrival: np.ndarray
    live: np.ndarray
    src: np.ndarray  # row of each slot's vote in the VoteArrays
    seq_of_rows: np.ndarray

    def seq(self, cols: np.ndarray) -> np.ndarray:
        """``seq`` of the slots' votes at the given tick columns."""
        return np.asarray(self.seq_of_rows[self.src[:, cols]])


def slot_table(
    votes: VoteArrays, groups: Mapping[int, np.ndarray], ticks: np.ndarray, effector: str
) -> SlotTable:
    """Gather each behavior's latest arrived vote at every tick (``searchsorted``).
    ``groups`` maps behavior codes, in increasing (= name) order, to their rows."""
    n = len(ticks)
    behaviors = [votes.names[c] for c in groups]
    nb = len(behaviors)
    val = np.zeros((nb, n))
    pri = np.zeros((nb, n))
    arr = np.zeros((nb, n), dtype=np.int64)
    src = np.zeros((nb, n), dtype=np.int64)
    live = np.zeros((nb, n), dtype=bool)
    for j, rows in enumerate(groups.values()):
        a = votes.arrival_ns[rows]
        idx = np.searchsorted(a, ticks, side="right") - 1  # latest arrival <= t (last seq)
        has = idx >= 0
        k = np.where(has, idx, 0)  # gather from the group's own (contiguous) columns
        arr[j] = a[k]
        live[j] = has & (ticks < arr[j] + votes.lifetime_ns[rows][k])
        val[j] = votes.value[rows][k]
        pri[j] = votes.priority[rows][k]
        src[j] = rows[k]
    return SlotTable(effector, behaviors, ticks, val, pri, arr, live, src, votes.seq)


BLOCK_TICKS = 8192  # ticks fused at once: keeps the (behaviors x ticks) temporaries in cache


def fuse_slots(
    table: SlotTable,
    spec: EffectorSpec,
    p_max: float,
    *,
    include: np.ndarray | None = None,
    name: str = "weighted",
) -> Replayed:
    """``weighted`` over a slot table, vectorized over ticks, bit-identical to the scalar
    policy (see the module doc). ``include`` (a bool per behavior) re-fuses as if only those
    behaviors had voted: leave-one-out and Shapley values use it. Works through the ticks in
    blocks of :data:`BLOCK_TICKS`, so that its temporaries stay small whatever the run."""
    n = len(table.ticks)
    raw = np.empty(n)
    mode = np.empty(n, dtype=np.int8)
    n_live = np.empty(n, dtype=np.int64)
    w_idx = np.full(n, -1, dtype=np.int64)
    for b0 in range(0, n, BLOCK_TICKS):
        cols = slice(b0, min(n, b0 + BLOCK_TICKS))
        _fuse_block(table, cols, p_max, include, raw, mode, n_live, w_idx)
    # p*x can overflow to inf and inf/inf is NaN: the live effector refuses such a value
    # (run_policy) and holds idle, so the batch does the same, with the same message
    bad = np.flatnonzero(np.isnan(raw) & (mode != int(Mode.IDLE)))  # idle ticks: 0/0, unused
    errors, first_error = len(bad), None
    if errors:
        mode[bad] = int(Mode.IDLE)
        w_idx[bad] = -1
        first_error = (f"policy {name!r} returned nan on effector {spec.name!r} at "
                       f"t={int(table.ticks[bad[0]])} ns")  # fmt: skip
    out = _np_bound(raw, spec.lo, spec.hi)
    clamped = out != raw
    idle = mode == int(Mode.IDLE)
    if idle.any():
        first = _np_bound(np.array([spec.idle.value]), spec.lo, spec.hi)[0]
        if spec.idle.rule == "fixed":
            out[idle] = first
            clamped[idle] = first != spec.idle.value
        else:  # hold: the previous output, the initial value before any
            prev = np.maximum.accumulate(np.where(~idle, np.arange(n), -1))
            held = np.where(prev >= 0, out[np.maximum(prev, 0)], first)
            out = np.where(idle, held, out)
            clamped[idle] = False
            lead = np.flatnonzero(idle & (prev < 0))
            if lead.size:
                clamped[lead[0]] = first != spec.idle.value
    names = np.array([None, *table.behaviors], dtype=object)
    winner: list[str | None] = names[w_idx + 1].tolist()
    return Replayed(name, spec.name, table.ticks, out, mode, winner, n_live, clamped,
                    errors, first_error, engine="batch")  # fmt: skip


def _fuse_block(
    table: SlotTable,
    cols: slice,
    p_max: float,
    include: np.ndarray | None,
    raw: np.ndarray,
    mode: np.ndarray,
    n_live: np.ndarray,
    w_idx: np.ndarray,
) -> None:
    """Fuse the ticks ``cols``; writes the unclamped value, the mode, the live count and the
    override winner's row (-1 for none) into the output arrays."""
    val, pri, arr = table.value[:, cols], table.priority[:, cols], table.arrival[:, cols]
    live = table.live[:, cols] if include is None else table.live[:, cols] & include[:, None]
    n = val.shape[1]
    nb = val.shape[0]

    # 1. override: the live p_max vote with the largest (arrival, seq)
    over = live & (pri == p_max)
    any_over = over.any(axis=0)
    over_val = np.zeros(n)
    hit = np.flatnonzero(any_over)
    if hit.size:  # only the override ticks need the (arrival, seq) comparison
        o, a = over[:, hit], arr[:, hit]
        key_a = np.where(o, a, _I64_MIN).max(axis=0)
        cand = o & (a == key_a)
        w = np.where(cand, table.seq(hit + cols.start), _I64_MIN).argmax(axis=0)
        w_idx[cols][hit] = w
        over_val[hit] = val[w, hit]

    # 2. fused / 3. fallback: sums row by row in behavior order, as the scalar loop adds
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # NaN: see fuse_slots
        pos = live & (pri > 0.0)
        pv = np.where(pos, pri * val, 0.0)
        pw = np.where(pos, pri, 0.0)
        lv = np.where(live, val, 0.0)
        num = np.zeros(n)
        den = np.zeros(n)
        tot = np.zeros(n)
        for j in range(nb):  # in place, row after row: the scalar loop's order
            np.add(num, pv[j], out=num)
            np.add(den, pw[j], out=den)
            np.add(tot, lv[j], out=tot)
        # The bounds may come from numpy's reductions: of equal minima only 0.0 and -0.0 differ
        # in bits, and a mean of values >= ±0 is never < 0 (nor one of values <= ±0 > 0), so a
        # zero bound never changes the result.
        lo_p = np.where(pos, val, math.inf).min(axis=0, initial=math.inf)
        hi_p = np.where(pos, val, -math.inf).max(axis=0, initial=-math.inf)
        lo_a = np.where(live, val, math.inf).min(axis=0, initial=math.inf)
        hi_a = np.where(live, val, -math.inf).max(axis=0, initial=-math.inf)
        nl = live.sum(axis=0).astype(np.int64)
        has_pos = den > 0.0
        fused = _np_bound(num / den, lo_p, hi_p)
        mean = _np_bound(tot / nl, lo_a, hi_a)
    md = np.full(n, int(Mode.IDLE), dtype=np.int8)
    md[nl > 0] = int(Mode.FALLBACK)
    md[has_pos] = int(Mode.FUSED)
    md[any_over] = int(Mode.OVERRIDE)
    raw[cols] = np.where(any_over, over_val, np.where(has_pos, fused, mean))
    mode[cols] = md
    n_live[cols] = nl


def _np_bound(x: np.ndarray, lo: Any, hi: Any) -> np.ndarray:
    """:func:`bbs_replay.fusion.bound`, elementwise, by the same strict comparisons."""
    return np.where(x < lo, lo, np.where(x > hi, hi, x))


# --------------------------------------------------------------------------- whole logs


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

    def slot_table(self, effector: str) -> SlotTable:
        return slot_table(self.arrays, self.groups[effector], self.ticks[effector], effector)

    def votes_of(self, effector: str) -> VoteArrays:
        """The effector's votes alone, in ``(arrival_ns, seq)`` order (a copy)."""
        return _rows_of(self.arrays, self.groups[effector], effector)


def prepare(
    log: Any, what_if: WhatIf | None = None, effectors: Sequence[str] | None = None
) -> Prepared:
    """Apply ``what_if`` to ``log`` (a :class:`recorders.runlog.RunLog`) and group its votes.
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
    arrays = VoteArrays.from_frame(votes, "", cfg.behavior_names())
    eff_names, eff_codes = _names_and_codes(votes["effector"], specs)
    out_names, out_codes = _names_and_codes(log.outputs["effector"], specs)
    out_t = log.outputs["t_ns"].to_numpy()
    out_rows = _groups(out_codes, len(out_names))
    nbeh = len(arrays.names)
    # one stable sort by (effector, behavior) gives every effector's behavior groups
    pair_rows = _groups(eff_codes * nbeh + arrays.behavior, len(eff_names) * nbeh)
    groups, ticks = {}, {}
    for e in names:
        code = out_names.index(e) if e in out_names else -1
        ticks[e] = out_t[out_rows[code]] if code in out_rows else out_t[:0]  # no tick: empty
        base = eff_names.index(e) * nbeh if e in eff_names else -nbeh
        groups[e] = {k - base: r for k, r in pair_rows.items() if base <= k < base + nbeh}
    return Prepared(
        arrays,
        groups,
        ticks,
        {e: specs[e] for e in names},
        what_if.p_max if what_if.p_max is not None else cfg.p_max,
        what_if.supersede if what_if.supersede is not None else cfg.supersede,
    )


def replay_log(
    log: Any,
    policy: str | Policy,
    what_if: WhatIf | None = None,
    *,
    engine: Engine = "auto",
    effectors: Sequence[str] | None = None,
    prepared: Prepared | None = None,
) -> dict[str, Replayed]:
    """Re-fuse every effector of ``log`` (a :class:`recorders.runlog.RunLog`) at its logged
    tick times under ``policy``, after ``what_if`` changes to the votes (or from an already
    ``prepared`` log, to replay several policies without regrouping)."""
    pol = get_policy(policy) if isinstance(policy, str) else policy
    prep = prepared if prepared is not None else prepare(log, what_if, effectors)
    return {
        e: replay_effector(
            prep.arrays,
            prep.ticks[e],
            spec,
            pol,
            p_max=prep.p_max,
            supersede=prep.supersede,
            engine=engine,
            groups=prep.groups[e],
        )
        for e, spec in prep.specs.items()
    }


def compare(live: pl.DataFrame, rep: Replayed) -> dict[str, Any]:
    """Replayed against live outputs of one effector at the same ticks (design issue 5)."""
    lv = live["value"].to_numpy()
    n = len(rep.value)
    if len(lv) != n:
        raise ConfigError(f"effector {rep.effector!r}: {len(lv)} live ticks, {n} replayed")
    diff = np.abs(rep.value - lv)
    # bit-level: 0.0 against -0.0 counts as a change, as a different bit pattern does
    changed = np.ascontiguousarray(rep.value).view(np.int64) != np.ascontiguousarray(lv).view(
        np.int64
    )
    first = int(rep.t_ns[np.argmax(changed)]) if changed.any() else None
    names = {int(m): m.name for m in Mode}
    modes = {m.name: int((rep.mode == int(m)).sum()) for m in Mode}
    live_modes = live["mode"].value_counts()
    live_counts = dict.fromkeys(names.values(), 0)
    for mname, cnt in zip(live_modes["mode"].to_list(), live_modes["count"].to_list(),
                          strict=True):  # fmt: skip
        live_counts[mname] = int(cnt)
    live_mode_codes = (
        live["mode"]
        .replace_strict({m.name: int(m) for m in Mode}, default=0, return_dtype=pl.Int8)
        .to_numpy()
    )
    return {
        "effector": rep.effector,
        "policy": rep.policy,
        "ticks": n,
        "max_abs_diff": float(diff.max()) if n else 0.0,
        "mean_abs_diff": float(diff.mean()) if n else 0.0,
        "rms_diff": float(np.sqrt(np.mean(diff * diff))) if n else 0.0,
        "frac_changed": float(changed.mean()) if n else 0.0,
        "first_divergence_ns": first,
        "frac_mode_changed": float((rep.mode != live_mode_codes).mean()) if n else 0.0,
        "modes": modes,
        "live_modes": live_counts,
        "errors": rep.errors,
        "first_error": rep.first_error,
    }


def series(live: pl.DataFrame, rep: Replayed) -> pl.DataFrame:
    """The per-tick series of one effector and policy, for CSV/Parquet export."""
    names = {int(m): m.name for m in Mode}
    return pl.DataFrame({
        "policy": [rep.policy] * len(rep.value),
        "effector": [rep.effector] * len(rep.value),
        "t_ns": rep.t_ns,
        "live_value": live["value"].to_numpy(),
        "value": rep.value,
        "abs_diff": np.abs(rep.value - live["value"].to_numpy()),
        "live_mode": live["mode"].to_list(),
        "mode": [names[int(m)] for m in rep.mode.tolist()],
        "winner": rep.winner,
        "n_live": rep.n_live,
        "clamped": rep.clamped,
    })  # fmt: skip


def outputs_frame(rep: Replayed) -> pl.DataFrame:
    """A replay in the shape of the log's ``outputs`` frame (for analyzers)."""
    names = {int(m): m.name for m in Mode}
    return pl.DataFrame({
        "effector": [rep.effector] * len(rep.value),
        "t_ns": rep.t_ns,
        "value": rep.value,
        "mode": [names[int(m)] for m in rep.mode.tolist()],
        "n_live": rep.n_live,
        "winner": rep.winner,
        "clamped": rep.clamped,
    }, schema_overrides={"winner": pl.Utf8, "t_ns": pl.Int64})  # fmt: skip
