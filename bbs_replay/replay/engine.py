"""The one place that chooses an engine, and the replay of whole logs.

- the **batch** engine (``batch.py``) serves a policy that has a batch form
  (:meth:`~bbs_replay.policies.Policy.batchable`: the ten of ``builtin.py``), under any
  live rule and supersede setting;
- the **generic** engine (``generic.py``) serves every policy: compiled live sets, the
  policy's per-tick function once per tick (a user's own policy without a batch form);
- the **live** engine (``generic.py``) is the live effector's own loop, the reference; it
  also serves a policy on an effector whose ``EffectorEnv`` has triggers (event-driven) or
  sensor readings (``twist_mux`` with locks).

All give the same bits. :func:`replay_effector` decides between them; the analyzers ask it
for "this effector under this policy, with only these behaviors" (``groups`` from
:meth:`Prepared.only`) without preparing the log again.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal

import numpy as np
import polars as pl

from ..errors import ConfigError
from ..policies import Policy, get_policy
from ..runlog import EffectorSpec, RunLog
from .batch import replay_batch
from .generic import replay_generic, replay_live
from .prepare import EffectorEnv, Prepared, Ticks, VoteArrays, prepare
from .result import Replayed
from .whatif import WhatIf

Engine = Literal["auto", "generic", "batch", "live"]
ENGINES: tuple[Engine, ...] = ("auto", "generic", "batch", "live")


def uses_batch(policy: Policy, supersede: bool, engine: Engine = "auto") -> bool:
    """Whether ``engine`` means the batch engine for ``policy`` under the run's
    ``supersede``; asking for ``batch`` where it does not apply is a ConfigError."""
    ok = policy.batchable(supersede)
    if engine == "batch" and not ok:
        raise ConfigError(f"the batch engine does not support policy {policy.name!r} here")
    return engine == "batch" or (engine == "auto" and ok)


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
    rows: np.ndarray | None = None,
    include: Sequence[str] | None = None,
    env: EffectorEnv | None = None,
) -> Replayed:
    """Re-fuse one effector's ``votes`` (sorted by ``(arrival_ns, seq)``) at ``ticks``.

    ``rows`` (this effector's rows of ``votes``, in order) or ``groups`` (behavior code to
    rows) let the caller pass votes of several effectors and select this one's without
    copying; ``include`` keeps only those behaviors' votes, as if the others had not voted.
    ``env`` is what the policy may read besides the votes (batch forms read votes only; the
    generic engine passes on its configuration and ranks, and for an effector whose policy
    reads triggers or sensor readings the live engine walks the ticks)."""
    if isinstance(votes, pl.DataFrame):
        votes = VoteArrays.from_frame(votes, spec.name)
    if rows is None:
        rows = rows_of_groups(groups) if groups is not None else np.arange(len(votes))
    if include is not None:
        keep = np.zeros(len(votes.names), dtype=bool)
        keep[[k for k, b in enumerate(votes.names) if b in set(include)]] = True
        rows = rows[keep[votes.behavior[rows]]]
    if uses_batch(policy, supersede, engine):
        return replay_batch(votes, ticks, spec, policy, p_max=p_max, supersede=supersede,
                            rows=rows)  # fmt: skip
    own = votes.take(rows, spec.name)
    reads = env is not None and (env.event_driven or bool(env.readings))
    fn = replay_live if engine == "live" or reads else replay_generic
    return fn(own, ticks, spec, policy, p_max=p_max,
              supersede=policy.uses_supersede(supersede), env=env)  # fmt: skip


def rows_of_groups(groups: Mapping[int, np.ndarray]) -> np.ndarray:
    return np.sort(np.concatenate([np.zeros(0, np.int64), *groups.values()]))


def replay_prepared(
    prep: Prepared,
    effector: str,
    policy: Policy,
    *,
    behaviors: Sequence[str] | None = None,
    engine: Engine = "auto",
) -> Replayed:
    """One effector of a prepared log under ``policy``, with only ``behaviors`` voting
    (``None``: all of them)."""
    return replay_effector(prep.arrays, prep.ticks[effector], prep.specs[effector], policy,
                           p_max=prep.p_max, supersede=prep.supersede, engine=engine,
                           rows=prep.rows_of(effector), include=behaviors,
                           env=prep.env.get(effector))  # fmt: skip


def replay_log(
    log: RunLog,
    policy: str | Policy,
    what_if: WhatIf | None = None,
    *,
    engine: Engine = "auto",
    effectors: Sequence[str] | None = None,
    prepared: Prepared | None = None,
    ticks: Ticks = "logged",
) -> dict[str, Replayed]:
    """Re-fuse every effector of ``log`` at its logged tick times (or at ``ticks``:
    ``"arrivals"``, a period in ns) under ``policy`` (a name the caller gives, or a
    :class:`Policy`), after ``what_if`` changes to the votes (or from an already
    ``prepared`` log, to replay several policies without regrouping)."""
    pol = get_policy(policy) if isinstance(policy, str) else policy
    prep = prepared if prepared is not None else prepare(log, what_if, effectors, ticks=ticks)
    return {e: replay_prepared(prep, e, pol, engine=engine) for e in prep.specs}
