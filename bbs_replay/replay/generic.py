"""The per-tick engines, which serve every policy:

- ``generic``: the live sets come from the compiled live walker
  (:class:`~bbs_replay.policies.batch.LiveWalker`, the bookkeeping of ``LiveSet``
  vectorized), and the policy's per-tick function is called once per tick, the very
  function the live effector calls; each vote becomes a :class:`Vote` once. This is how a
  user's own policy is replayed.
- ``live``: the live effector's own loop, a :class:`~bbs_replay.fusion.LiveSet` fed the
  arrived votes tick by tick (:func:`generic_ticks`); the reference the others are checked
  against, and what the attribution of a policy without a vectorized one walks.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import pairwise
from types import NoneType

import numpy as np

from ..errors import PolicyError
from ..fusion import FuseContext, Fusion, LiveSet, finish
from ..interrupts import is_stop
from ..policies import Policy
from ..records import Mode, Reading
from ..runlog import EffectorSpec
from ..vote import Vote
from .batch import BLOCK_TICKS, Collector, finish_all, walker
from .prepare import EffectorEnv, VoteArrays
from .result import Replayed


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
    fusion: Fusion  # the policy's answer before the idle rule and the clamp
    context: FuseContext  # the policy's context at this tick (reused: read it at once)


def generic_ticks(
    votes: Sequence[Vote],
    ticks: np.ndarray,
    spec: EffectorSpec,
    policy: Policy,
    *,
    p_max: float,
    supersede: bool,
    env: EffectorEnv | None = None,
) -> Iterator[Tick]:
    """Walk ``ticks`` as the live effector does: feed a :class:`LiveSet` the votes that have
    arrived (``votes`` in ``(arrival_ns, seq)`` order), call the policy, apply the idle rule
    and the clamp. A policy error makes that tick idle and is reported in ``Tick.error``.

    ``env`` fills the context's extra fields: for an event-driven effector the ``trigger``
    (the latest vote arriving at exactly the tick's time, else ``None``), the latest
    ``readings`` of the effector's sensors, the log's ``config`` for this policy, ``ranks``.
    """
    live_set = LiveSet(supersede=supersede, consume_once=policy.live_rule == "consume_once")
    env = env or EffectorEnv()
    ctx = FuseContext(0, p_max, spec.name, spec.lo, spec.hi,
                      config=env.config.get(policy.name, {}), ranks=env.ranks)  # fmt: skip
    streams = {name: list(rs) for name, rs in env.readings.items()}
    latest: dict[str, Reading | None] = dict.fromkeys(streams)
    pos = dict.fromkeys(streams, 0)
    last: float | None = None
    k, nv = 0, len(votes)
    for i, t in enumerate(ticks.tolist()):
        while k < nv and votes[k].arrival_ns <= t:
            live_set.add(votes[k])
            k += 1
        live = live_set.live(t)
        ctx.t_ns = t
        if env.event_driven:
            ctx.trigger = votes[k - 1] if k and votes[k - 1].arrival_ns == t else None
        for name, rs in streams.items():
            j = pos[name]
            while j < len(rs) and rs[j].t_ns <= t:
                j += 1
            pos[name] = j
            latest[name] = rs[j - 1] if j else None
        if streams:
            ctx.readings = dict(latest)
        error = None
        try:
            fusion = policy.run(live, ctx)
        except PolicyError as err:
            error = str(err)
            fusion = Fusion(None, Mode.IDLE)
        v, m, w, c = finish(fusion, spec.lo, spec.hi, spec.idle, last)
        last = v
        yield Tick(i, t, live, v, m, w, c, error, fusion, ctx)


def replay_generic(
    votes: VoteArrays,
    ticks: np.ndarray,
    spec: EffectorSpec,
    policy: Policy,
    *,
    p_max: float,
    supersede: bool,
    env: EffectorEnv | None = None,
) -> Replayed:
    """The per-tick policy over the live walker's live sets (see the module's doc). Of
    ``env`` it passes the configuration and ranks (the engine sends an effector whose
    policy reads triggers or readings to the live engine).

    Why it is written this way: with the bookkeeping compiled, what is left is Python's
    own cost per tick and per vote, so each vote becomes a :class:`Vote` once (only when
    it is live at some tick), a block's live sets are one flat list of votes that each
    tick slices, the loop calls the policy's function and nothing else, and its answers
    are checked after the loop, all at once where they are plain (``_answers``). The
    cyclic garbage collector is paused meanwhile (:func:`collector_paused`)."""
    n = len(ticks)
    col = Collector(n, votes.names)
    env = env or EffectorEnv()
    ctx = FuseContext(0, p_max, spec.name, spec.lo, spec.hi,
                      config=env.config.get(policy.name, {}), ranks=env.ranks)  # fmt: skip
    with collector_paused():
        answers = _fuse_ticks(votes, ticks, spec, policy, p_max, supersede, ctx, col)
        idle, winners = _answers(answers, policy, ctx, ticks, col)
        del answers  # (freed before the collector is back: its next pass has less to walk)
    return finish_all(policy.name, spec, ticks, col, "generic", idle, winners)


def _fuse_ticks(votes: VoteArrays, ticks: np.ndarray, spec: EffectorSpec, policy: Policy,
                p_max: float, supersede: bool, ctx: FuseContext,
                col: Collector) -> list[object]:  # fmt: skip
    """``replay_generic``'s loop: the policy's answer at every tick, as it returned it (a
    :class:`_Raised` where it raised); the live counts into ``col``."""
    w = walker(votes, spec, p_max, policy, supersede)
    built = np.zeros(len(votes), dtype=bool)
    vote_of = np.empty(len(votes), dtype=object)  # each vote's Vote, once built
    fuse = policy.fuse
    answers: list[object] = []
    add = answers.append
    for b0 in range(0, len(ticks), BLOCK_TICKS):
        table = w.table(ticks[b0 : b0 + BLOCK_TICKS])
        rows = table.rows
        if len(rows):  # the rows live for the first time: in [lo, hi]
            lo, hi = int(rows.min()), int(rows.max()) + 1
            before = built[lo:hi].copy()
            built[rows] = True
            need = lo + np.flatnonzero(built[lo:hi] & ~before)
            vote_of[need] = np.fromiter(votes.take(need, spec.name).to_votes(), dtype=object,
                                        count=len(need))  # (one object each: a Vote is a tuple)
        flat = vote_of[rows].tolist()
        st = table.start.tolist()
        lives = [flat[i:j] for i, j in pairwise(st)]
        for t, live in zip(table.ticks.tolist(), lives, strict=True):
            ctx.t_ns = t
            try:
                add(fuse(live, ctx))
            except BaseException as err:
                if is_stop(err):
                    raise
                add(_Raised(policy.raised(err, ctx)))
        col.out.n_live[b0 : b0 + len(table)] = np.diff(table.start)
    return answers


class _Raised:
    """In the answers of ``replay_generic``'s loop: a tick whose policy raised."""

    __slots__ = ("error",)

    def __init__(self, error: PolicyError) -> None:
        self.error = error


def _answers(answers: list[object], policy: Policy, ctx: FuseContext, ticks: np.ndarray,
             col: Collector) -> tuple[np.ndarray, list[str | None]]:  # fmt: skip
    """The policy's answers, tick by tick, into ``col`` (value, mode; errors in tick
    order), as :meth:`Policy.run` normalizes them: returns the ticks without a value and
    the winners. Where every answer is a ``Fusion`` of a finite float (or of no value,
    idle) with a ``Mode`` and a string winner or none, or every one a finite float, which
    ``run`` returns as they are, they are checked all at once; otherwise each one goes
    through :meth:`Policy.answer`."""
    o = col.out
    n = len(answers)
    kinds = set(map(type, answers))
    values: list[float | None]
    if kinds == {float}:  # plain floats: FUSED, no winner
        values = answers  # type: ignore[assignment]
        if n and np.isfinite(np.array(values)).all():
            o.raw[:] = values
            o.mode[:] = int(Mode.FUSED)
            return np.zeros(n, dtype=bool), [None] * n
    elif kinds <= {Fusion}:
        fusions: list[Fusion] = answers  # type: ignore[assignment]
        values = [f.value for f in fusions]
        modes = [f.mode for f in fusions]
        names = [f.winner for f in fusions]
        plain = (set(map(type, modes)) <= {Mode} and set(map(type, values)) <= {float, NoneType}
                 and set(map(type, names)) <= {str, NoneType})  # fmt: skip
        if plain:
            mode = np.array(modes, dtype=np.int8)
            if None in values:
                idle = np.array([v is None for v in values], dtype=bool)
                raw = np.array([0.0 if v is None else v for v in values])
            else:
                idle = np.zeros(n, dtype=bool)
                raw = np.array(values, dtype=np.float64)
            if np.isfinite(raw).all() and (mode[idle] == int(Mode.IDLE)).all():
                o.raw[:], o.mode[:] = raw, mode
                if not idle.any():
                    return idle, names
                return idle, [None if v is None else w for v, w in zip(values, names, strict=True)]
    # anything else: one by one, as run() does
    idle_fusion = Fusion(None, Mode.IDLE)
    out: list[Fusion] = []
    any_live = (o.n_live > 0).tolist()
    for i, (a, t) in enumerate(zip(answers, ticks.tolist(), strict=True)):
        if isinstance(a, _Raised):
            col.error(str(a.error))
            out.append(idle_fusion)
            continue
        ctx.t_ns = t
        try:
            out.append(policy.answer(a, any_live[i], ctx))
        except PolicyError as err:
            col.error(str(err))
            out.append(idle_fusion)
    values = [f.value for f in out]
    idle = np.fromiter((v is None for v in values), dtype=bool, count=n)
    o.raw[:] = [0.0 if v is None else v for v in values]
    o.mode[:] = [f.mode for f in out]
    return idle, [None if f.value is None else f.winner for f in out]


@contextmanager
def collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off for the ``with`` block (as it was after).

    Why: the generic engine builds up to a million small objects (a ``Vote`` per live vote,
    a list per tick, the answers), none in a reference cycle; with the collector on, each
    of its passes walks every one of them built so far, which measured about half the
    engine's time on a million votes. Anything a user's policy leaves in a cycle meanwhile
    is collected at the next pass after the block."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def replay_live(
    votes: VoteArrays,
    ticks: np.ndarray,
    spec: EffectorSpec,
    policy: Policy,
    *,
    p_max: float,
    supersede: bool,
    env: EffectorEnv | None = None,
) -> Replayed:
    n = len(ticks)
    value = np.empty(n, dtype=np.float64)
    mode = np.empty(n, dtype=np.int8)
    n_live = np.empty(n, dtype=np.int64)
    clamped = np.empty(n, dtype=bool)
    winner: list[str | None] = [None] * n
    errors, first_error = 0, None
    for tk in generic_ticks(votes.to_votes(), ticks, spec, policy, p_max=p_max,
                            supersede=supersede, env=env):  # fmt: skip
        i = tk.index
        value[i], mode[i], n_live[i], clamped[i], winner[i] = (
            tk.value, tk.mode, len(tk.live), tk.clamped, tk.winner
        )  # fmt: skip
        if tk.error is not None:
            errors += 1
            first_error = first_error or tk.error
    return Replayed(policy.name, spec.name, ticks, value, mode, winner, n_live, clamped,
                    errors, first_error, "live")  # fmt: skip


