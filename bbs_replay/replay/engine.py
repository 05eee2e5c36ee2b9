"""The one place that chooses an engine, and the replay of whole logs.

- the **generic** engine (``generic.py``) serves every policy, tick by tick;
- the **batch** engine (``batch.py``) serves a policy that has a batch form, with one slot
  per behavior and lifetimes (:meth:`~bbs_replay.policies.Policy.batchable`).

Both give the same bits. :func:`replay_effector` decides between them; the analyzers ask it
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
from .batch import fuse_slots
from .generic import replay_generic
from .prepare import (
    EffectorEnv,
    Prepared,
    Ticks,
    VoteArrays,
    group_rows,
    prepare,
    rows_of,
    slot_table,
)
from .result import Replayed
from .whatif import WhatIf

Engine = Literal["auto", "generic", "batch"]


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
    env: EffectorEnv | None = None,
) -> Replayed:
    """Re-fuse one effector's ``votes`` (sorted by ``(arrival_ns, seq)``) at ``ticks``.

    ``groups`` (behavior code to row indices into ``votes``, rows in order) lets the caller
    pass votes of several effectors and select this one's, or some behaviors' only, without
    copying. ``env`` is what the policy may read besides the votes (the generic engine
    passes it on; batch forms read votes only)."""
    if isinstance(votes, pl.DataFrame):
        votes = VoteArrays.from_frame(votes, spec.name)
    if uses_batch(policy, supersede, engine):
        if groups is None:
            groups = group_rows(votes.behavior, len(votes.names))
        return fuse_slots(slot_table(votes, groups, ticks, spec.name), spec, p_max,
                          policy=policy)  # fmt: skip
    if groups is not None:
        votes = rows_of(votes, groups, spec.name)
    return replay_generic(votes, ticks, spec, policy, p_max=p_max,
                          supersede=policy.uses_supersede(supersede), env=env)  # fmt: skip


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
    groups = prep.groups[effector] if behaviors is None else prep.only(effector, behaviors)
    return replay_effector(prep.arrays, prep.ticks[effector], prep.specs[effector], policy,
                           p_max=prep.p_max, supersede=prep.supersede, engine=engine,
                           groups=groups, env=prep.env.get(effector))  # fmt: skip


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
