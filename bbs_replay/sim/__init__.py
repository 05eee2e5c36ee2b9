"""The boat-and-buoys simulation (the seed's Player/Stage demo).

A boat in a canal passes an ordered line of buoys, avoids rocks and a slow moving craft,
wanders when it sees nothing, and docks at the end. Built on the runtime's public API only;
the runtime knows nothing of it. See ``docs/simulation.md``.

    from bbs_replay.sim import load_scenario, simulate
    summary = simulate(load_scenario("default"), seed=3)
    summary.mission   # {"buoys_passed": 7, "collisions": 0, "docked": True, ...}
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from ..agent import Agent
from ..components import Effector
from ..fusion import Idle
from ..records import EffectorOutput
from ..sinks import RunSummary, Sink
from ..stop import StopFlag
from ..timeutil import hz, millis
from .behaviors import AvoidObstacle, Cruise, Dock, KeepInCanal, TrackBuoy, Wander
from .scenario import Config, Scenario, load_scenario, parse_scenario, scenario_names
from .sensors import Camera, Position, Sonar
from .world import Boat, CanalWorld

__all__ = [
    "Boat",
    "CanalWorld",
    "Config",
    "Scenario",
    "SimSetup",
    "build",
    "load_scenario",
    "parse_scenario",
    "scenario_names",
    "simulate",
]


@dataclass
class SimSetup:
    """An agent wired to its world, ready for ``agent.run(..., world=world)``."""

    scenario: Scenario
    agent: Agent
    world: CanalWorld
    seed: int
    policy: str
    duration_ns: int
    physics_period_ns: int

    def run(
        self,
        duration_ns: int | None = None,
        sinks: Iterable[Sink] = (),
        progress: Callable[[int], None] | None = None,
        stop: StopFlag | None = None,
    ) -> RunSummary:
        """Run the agent against the world for ``duration_ns`` (default: the scenario's;
        the run also ends shortly after the boat docks, or when ``stop`` is set)."""
        return self.agent.run(
            self.duration_ns if duration_ns is None else duration_ns,
            seed=self.seed,
            sinks=sinks,
            world=self.world,
            physics_period_ns=self.physics_period_ns,
            scenario=self.scenario.text,
            progress=progress,
            stop=stop,
        )


def build(scenario: Scenario, *, seed: int | None = None, policy: str | None = None) -> SimSetup:
    """Build the world and the agent (3 sensors, 6 behaviors, 2 effectors) of ``scenario``;
    ``seed`` and ``policy`` override the scenario's own."""
    cfg = scenario.config
    world = CanalWorld(cfg)
    boat = world.boat
    max_turn = math.radians(cfg.boat.max_turn_rate_dps)
    p_max = cfg.scenario.p_max
    pol = policy if policy is not None else cfg.scenario.policy
    agent = Agent(p_max=p_max, policy=pol)
    sens, bh, eff = cfg.sensors, cfg.behaviors, cfg.effectors
    cruise = bh.cruise.speed_mps

    def set_speed(out: EffectorOutput) -> None:
        boat.cmd_speed = out.value

    def set_turn(out: EffectorOutput) -> None:
        boat.cmd_turn = out.value

    agent.add(
        Camera("camera", world, sens.camera),
        Position("position", world, sens.position),
        Sonar("sonar", world, sens.sonar),
        TrackBuoy("track_buoy", bh.track_buoy, max_turn),
        AvoidObstacle("avoid_obstacle", bh.avoid_obstacle, max_turn, p_max, cruise),
        Wander("wander", bh.wander, max_turn, world.rng),
        Dock("dock", bh.dock, max_turn, p_max, cruise),
        Cruise("cruise", bh.cruise, max_turn),
        KeepInCanal("keep_in_canal", bh.keep_in_canal, max_turn, cfg.world.width_m, boat.radius),
        Effector(
            "speed",
            hz(eff.speed.rate_hz),
            phase_ns=millis(eff.speed.phase_ms),
            jitter_ns=millis(eff.speed.jitter_ms),
            lo=0.0,
            hi=cfg.boat.max_speed_mps,
            idle=Idle.fixed(0.0),
            on_output=set_speed,
        ),
        Effector(
            "turn_rate",
            hz(eff.turn_rate.rate_hz),
            phase_ns=millis(eff.turn_rate.phase_ms),
            jitter_ns=millis(eff.turn_rate.jitter_ms),
            lo=-max_turn,
            hi=max_turn,
            idle=Idle.fixed(0.0),
            on_output=set_turn,
        ),
    )
    return SimSetup(
        scenario=scenario,
        agent=agent,
        world=world,
        seed=scenario.seed if seed is None else seed,
        policy=pol,
        duration_ns=scenario.duration_ns,
        physics_period_ns=scenario.physics_period_ns,
    )


def simulate(
    scenario: Scenario,
    *,
    seed: int | None = None,
    policy: str | None = None,
    duration_ns: int | None = None,
    sinks: Iterable[Sink] = (),
    progress: Callable[[int], None] | None = None,
) -> RunSummary:
    """Build and run ``scenario``; ``summary.mission`` holds the world's metrics. The run
    ends at ``duration_ns`` (default: the scenario's) or shortly after the boat docks."""
    return build(scenario, seed=seed, policy=policy).run(duration_ns, sinks, progress)


def warm_up(scenario: Scenario) -> None:
    """Build (the first run in an environment: a few seconds) or load from numba's cache
    (about 0.25 s) the simulation's compiled kernels now, by a throwaway simulated second
    of ``scenario`` with no sink. A real-time run calls it before its clock starts, so
    that its first ticks are not late by that much (an empty cache made a 4 s real-time
    run miss 201 deadlines)."""
    simulate(scenario, duration_ns=1_000_000_000)
