"""Runners for the sweep tests: top-level functions, so they pickle to worker processes."""

from __future__ import annotations

import os
from typing import Any

from bbs_replay.fleet.grid import RunSpec
from bbs_replay.fleet.worker import execute_run

CALLS: dict[int, int] = {}


def flaky(spec: RunSpec) -> dict[str, Any]:
    """Seed 1 always raises; seed 2 raises on its first call only (in this process)."""
    CALLS[spec.seed] = CALLS.get(spec.seed, 0) + 1
    if spec.seed == 1:
        raise RuntimeError("boom on seed 1")
    if spec.seed == 2 and CALLS[spec.seed] == 1:
        raise RuntimeError("a passing glitch")
    return execute_run(spec)


def dies_on_seed_1(spec: RunSpec) -> dict[str, Any]:
    """Kills its worker process on seed 1, every time."""
    if spec.seed == 1:
        os._exit(3)
    return execute_run(spec)


def short_scenario_text() -> str:
    """The default scenario cut to its first 75 m (two buoys, the dock at 70 m) with a
    shorter avoidance range: runs of about 40 simulated seconds, some of which collide."""
    import tomllib

    from bbs_replay.fleet.grid import dump_toml
    from bbs_replay.sim import load_scenario

    d = tomllib.loads(load_scenario("default").text)
    d["scenario"]["name"] = "short"
    world = d["world"]
    world["length_m"] = 75.0
    world["buoys"] = world["buoys"][:2]
    world["obstacles"] = [o for o in world["obstacles"] if o["x"] < 70]
    world["dock"]["x"] = 70.0
    d["behaviors"]["avoid_obstacle"]["safe_m"] = 7.0
    return dump_toml(d)


def die(_arg: Any) -> None:
    """Kills its worker process."""
    os._exit(3)


def same(x: Any) -> Any:
    return x
