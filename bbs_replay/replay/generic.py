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

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import PolicyError
from ..fusion import FuseContext, Fusion, LiveSet, finish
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
    tick slices, and the answers are unpacked after the loop, not inside it."""
    w = walker(votes, spec, p_max, policy, supersede)
    n = len(ticks)
    col = Collector(n, votes.names)
    built = np.zeros(len(votes), dtype=bool)
    vote_of: list[Vote] = [None] * len(votes)  # type: ignore[list-item]  # filled below
    env = env or EffectorEnv()
    ctx = FuseContext(0, p_max, spec.name, spec.lo, spec.hi,
                      config=env.config.get(policy.name, {}), ranks=env.ranks)  # fmt: skip
    run = policy.run
    idle_fusion = Fusion(None, Mode.IDLE)
    answers: list[Fusion] = []
    add = answers.append
    for b0 in range(0, n, BLOCK_TICKS):
        table = w.table(ticks[b0 : b0 + BLOCK_TICKS])
        need = np.unique(table.rows)
        need = need[~built[need]]
        built[need] = True
        for r, v in zip(need.tolist(), votes.take(need, spec.name).to_votes(), strict=True):
            vote_of[r] = v
        flat = [vote_of[r] for r in table.rows.tolist()]
        st = table.start.tolist()
        for i, t in enumerate(table.ticks.tolist()):
            ctx.t_ns = t
            try:
                add(run(flat[st[i] : st[i + 1]], ctx))
            except PolicyError as err:
                col.error(str(err))
                add(idle_fusion)
        col.out.n_live[b0 : b0 + len(table)] = np.diff(table.start)
    values = [f.value for f in answers]
    idle = np.fromiter((v is None for v in values), dtype=bool, count=n)
    o = col.out
    o.raw[:] = [0.0 if v is None else v for v in values] if idle.any() else values
    o.mode[:] = [f.mode for f in answers]
    winners = [None if f.value is None else f.winner for f in answers]
    return finish_all(policy.name, spec, ticks, col, "generic", idle, winners)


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


