"""Whole runs: the seed's rule succeeds on the default scenario, other policies do worse,
and a run is a pure function of (scenario, seed, policy)."""

from __future__ import annotations

import itertools
import json
from typing import Any

import pytest

from bbs_replay import MemorySink, Mode, available
from bbs_replay.sim import build, load_scenario, simulate

SEEDS = range(10)


@pytest.fixture(scope="module")
def results() -> dict[str, list[dict[str, Any]]]:
    sc = load_scenario("default")
    return {
        pol: [simulate(sc, seed=s, policy=pol).mission for s in SEEDS]
        for pol in ("weighted", "plain_mean", "priority_wta")
    }


def test_weighted_succeeds_on_every_seed(results: dict[str, list[dict[str, Any]]]) -> None:
    for seed, m in zip(SEEDS, results["weighted"], strict=True):
        assert m["buoys_passed"] == m["buoys_total"] == 7, (seed, m)
        assert m["buoys_missed"] == 0, (seed, m)
        assert m["collisions"] == 0, (seed, m)
        assert m["docked"] is True, (seed, m)
        assert m["min_clearance_m"] > 0.0
        assert 60.0 < m["time_to_finish_s"] < 240.0
        assert m["path_length_m"] > 190.0


def test_plain_mean_never_docks_and_collides(results: dict[str, list[dict[str, Any]]]) -> None:
    """Priorities ignored: the dock's slow-down is averaged with cruise and wander, so the boat
    never stops in the berth; the avoidance is diluted, so it hits things."""
    plain = results["plain_mean"]
    assert [m["docked"] for m in plain] == [False] * len(SEEDS)
    assert all(m["time_to_finish_s"] is None for m in plain)
    assert sum(m["collisions"] for m in plain) >= 3
    assert sum(m["collisions"] > 0 for m in plain) >= 3


def test_priority_wta_is_slower_and_misses_buoys(results: dict[str, list[dict[str, Any]]]) -> None:
    """Winner takes all: one behavior steers at a time, so the boat swings wide after each
    buoy (slower on every seed, a longer path) and sometimes misses one."""
    wta, weighted = results["priority_wta"], results["weighted"]
    for m, w in zip(wta, weighted, strict=True):
        assert m["time_to_finish_s"] is None or m["time_to_finish_s"] > w["time_to_finish_s"]
        assert m["path_length_m"] > w["path_length_m"]
    assert sum(m["buoys_passed"] for m in wta) < sum(m["buoys_passed"] for m in weighted)
    assert any(m["buoys_missed"] > 0 for m in wta)


def test_same_seed_same_run_bit_for_bit() -> None:
    sc = load_scenario("default")

    def run(seed: int) -> tuple[MemorySink, dict[str, Any]]:
        sink = MemorySink()
        summary = simulate(sc, seed=seed, sinks=[sink])
        return sink, summary.mission

    a, ma = run(5)
    b, mb = run(5)
    assert ma == mb
    assert a.readings == b.readings and a.votes == b.votes and a.outputs == b.outputs
    assert a.events == b.events and a.worlds == b.worlds
    c, mc = run(6)
    assert c.readings != a.readings and mc != ma


def test_run_ends_shortly_after_docking_and_logs_everything() -> None:
    sc = load_scenario("default")
    sink = MemorySink()
    summary = simulate(sc, seed=1, sinks=[sink])
    m = summary.mission
    assert m["docked"]
    end_s = summary.end_ns / 1e9
    assert m["time_to_finish_s"] < end_s <= m["time_to_finish_s"] + 1.1
    assert sink.run is not None and sink.run.scenario == sc.text and sink.run.seed == 1
    # every behavior voted, each effector has outputs, override happened near the dock
    assert {v.behavior for v in sink.votes} == {
        "track_buoy",
        "avoid_obstacle",
        "wander",
        "dock",
        "cruise",
        "keep_in_canal",
    }
    speed = sink.outputs_of("speed")
    assert any(o.mode is Mode.OVERRIDE and o.winner == "dock" for o in speed)
    assert all(0.0 <= o.value <= 3.0 for o in speed)
    assert {r.sensor for r in sink.readings} == {"camera", "position", "sonar"}
    # world snapshots at most every 100 ms, JSON-able
    times = [t for t, _ in sink.worlds]
    assert all(b - a >= 100_000_000 for a, b in itertools.pairwise(times))
    json.dumps([s for _, s in sink.worlds[:5]])
    json.dumps(summary.mission)


def test_build_exposes_the_setup_and_overrides() -> None:
    sc = load_scenario("default")
    setup = build(sc, seed=3, policy="priority_wta")
    assert setup.seed == 3 and setup.agent.policy_name == "priority_wta"
    assert setup.duration_ns == sc.duration_ns and setup.physics_period_ns == 10_000_000
    desc = {c["name"]: c for c in setup.agent.describe()["components"]}
    periods = {n: desc[n]["period_ns"] for n in ("avoid_obstacle", "track_buoy", "wander", "dock")}
    assert len(set(periods.values())) == 4, "behaviors run at different rates"
    assert desc["speed"]["lo"] == 0.0 and desc["speed"]["idle"] == {"rule": "fixed", "value": 0.0}
    assert build(sc).seed == sc.seed and build(sc).policy == "weighted"


def test_duration_override_and_progress() -> None:
    sc = load_scenario("harder")
    seen: list[int] = []
    summary = simulate(sc, seed=0, duration_ns=10_000_000_000, progress=seen.append)
    assert summary.end_ns == 10_000_000_000
    assert not summary.mission["docked"] and summary.mission["buoys_passed"] == 0
    assert seen and all(isinstance(t, int) for t in seen)


@pytest.mark.parametrize("policy", [p.name for p in available()])
def test_every_registered_policy_runs_the_default_scenario_cleanly(policy: str) -> None:
    summary = simulate(load_scenario("default"), seed=0, policy=policy)
    assert summary.refused == {} and summary.faults == {}
    assert summary.mission["buoys_total"] == 7 and not summary.interrupted
