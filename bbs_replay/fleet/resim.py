"""Closed-loop re-simulation: run a scenario again, the boat following the new outputs.

Where replay (``bbs_replay.replay``) re-fuses the *logged* votes, re-simulation runs the
agent and the world again from a log's own metadata (scenario text, seed, duration), under
another policy or with what-if changes applied to the live agent:

- ``drop B``: behavior B starts switched off;
- ``set_priority`` / ``scale_priority``: B's ballots get that priority (saturating at
  ``p_max``); ``scale_lifetime``: their lifetimes are scaled (at least 1 ns);
- ``add_latency``: B's processing latency grows by that much;
- ``p_max``: the agent's maximum priority; ballots at the old maximum become overrides at
  the new one, as in replay;
- ``supersede``: one vote slot per behavior on or off.

So the same :class:`~bbs_replay.replay.WhatIf` means the same change in both, open and
closed loop.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from ..components import Behavior
from ..errors import ConfigError
from ..policies import logged_policy
from ..replay import WhatIf
from ..sim import Scenario, SimSetup, build, parse_scenario
from ..sinks import RunSummary, Sink
from ..vote import Ballot


def scenario_of(log: Any, what: str = "the log", *, trust: bool = False) -> Scenario:
    """The scenario a simulated log was recorded from (``bbs.run`` ``scenario``). The policy
    the scenario names is a log's name: never imported unless ``trust`` (design §5)."""
    text = getattr(log.config, "scenario", "") or ""
    if not text.strip():
        raise ConfigError(
            f"{what} holds no scenario in its bbs.run metadata: only simulated runs "
            "can be re-simulated"
        )
    try:
        meta = tomllib.loads(text).get("scenario", {})
    except tomllib.TOMLDecodeError:
        meta = {}  # parse_scenario says what is wrong
    if isinstance(meta, dict) and isinstance(meta.get("policy"), str):
        logged_policy(meta["policy"], trust=trust)
    return parse_scenario(text, source=f"{what} (bbs.run scenario)")


def _scale(factors: Mapping[str, float], name: str) -> float:
    f = 1.0
    for who, x in factors.items():
        if who in ("*", name):
            f *= x
    return f


def _ballot_changer(
    name: str, what_if: WhatIf, old_p_max: float, new_p_max: float
) -> Callable[[Any], Any] | None:
    life_f = _scale(what_if.scale_lifetime, name)
    prio_f = what_if.scale_priority.get(name)
    prio_set = what_if.set_priority.get(name)
    remap = what_if.p_max is not None and new_p_max != old_p_max
    if life_f == 1.0 and prio_f is None and prio_set is None and not remap:
        return None

    def change(b: Any) -> Any:
        if not isinstance(b, Ballot):
            return b  # the runtime refuses it, as it would have
        p = b.priority
        if isinstance(p, int | float) and not isinstance(p, bool):
            if remap and p == old_p_max:
                p = new_p_max
            if prio_f is not None:
                p = p * prio_f
            if prio_set is not None:
                p = prio_set
            p = min(max(float(p), 0.0), new_p_max)
        life = b.lifetime_ns
        if life_f != 1.0 and isinstance(life, int) and not isinstance(life, bool):
            life = max(1, round(life * life_f))
        return replace(b, priority=p, lifetime_ns=life)

    return change


def _wrap_step(b: Behavior, change: Callable[[Any], Any]) -> None:
    inner = b.step

    def step(t_ns: int, readings: Any) -> list[Any] | None:
        ballots = inner(t_ns, readings)
        return None if ballots is None else [change(x) for x in ballots]

    setattr(b, "step", step)  # noqa: B010 - an instance override of the method, on purpose


def apply_what_if(setup: SimSetup, what_if: WhatIf) -> SimSetup:
    """Apply ``what_if`` to the agent of ``setup`` (before its run); refuses a change naming
    a behavior the agent lacks, as replay does for a log."""
    agent = setup.agent
    what_if.check(agent.behaviors, agent.p_max)
    old_p_max = agent.p_max
    new_p_max = what_if.p_max if what_if.p_max is not None else old_p_max
    for name, b in agent.behaviors.items():
        if name in what_if.drop:
            b.enabled = False
        b.latency_ns += sum(ns for who, ns in what_if.add_latency_ns.items() if who in ("*", name))
        change = _ballot_changer(name, what_if, old_p_max, new_p_max)
        if change is not None:
            _wrap_step(b, change)
    agent.p_max = float(new_p_max)
    if what_if.supersede is not None:
        agent.supersede = what_if.supersede
    return setup


@dataclass(frozen=True)
class Resimulated:
    policy: str
    what_if: WhatIf
    summary: RunSummary

    @property
    def mission(self) -> dict[str, Any]:
        return dict(self.summary.mission)


def resimulate(
    scenario: Scenario,
    *,
    seed: int | None = None,
    policy: str | None = None,
    what_if: WhatIf | None = None,
    duration_ns: int | None = None,
    sinks: Iterable[Sink] = (),
    geometry_sink: Callable[[dict[str, Any]], Sink] | None = None,
    progress: Callable[[int], None] | None = None,
) -> Resimulated:
    """Run ``scenario`` closed-loop under ``policy`` (default: the scenario's) with
    ``what_if`` applied. ``geometry_sink(geometry)`` makes one more sink from the world's
    static geometry (for ``McapRecorder(path, geometry=...)``)."""
    wi = what_if if what_if is not None else WhatIf()
    setup = apply_what_if(build(scenario, seed=seed, policy=policy), wi)
    all_sinks = list(sinks)
    if geometry_sink is not None:
        all_sinks.append(geometry_sink(setup.world.geometry()))
    summary = setup.run(duration_ns, all_sinks, progress)
    return Resimulated(setup.policy, wi, summary)


def resimulate_log(
    log: Any,
    *,
    policy: str | None = None,
    what_if: WhatIf | None = None,
    geometry_sink: Callable[[dict[str, Any]], Sink] | None = None,
    what: str = "the log",
    trust: bool = False,
) -> Resimulated:
    """Re-simulate a simulated log from its own metadata: its scenario, seed and duration,
    under ``policy`` (the caller's name; default: the log's live policy, which is imported
    only with ``trust``)."""
    cfg = log.config
    if policy is None:
        policy = logged_policy(cfg.policy, trust=trust).name
    return resimulate(
        scenario_of(log, what, trust=trust),
        seed=int(cfg.seed),
        policy=policy,
        what_if=what_if,
        duration_ns=int(cfg.duration_ns),
        geometry_sink=geometry_sink,
    )
