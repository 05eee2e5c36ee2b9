"""The canal world, the boat model, the sensors and the behaviors, piece by piece."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import pytest

from bbs_replay import Reading
from bbs_replay.sim import CanalWorld, build, load_scenario, parse_scenario
from bbs_replay.sim.behaviors import AvoidObstacle, Dock, KeepInCanal, TrackBuoy, Wander

DT = 10_000_000  # 10 ms

OPEN = """
[world]
start = { x = 5.0, y = 15.0, heading_deg = 0.0 }
[[world.buoys]]
x = 100.0
y = 15.0
[[world.buoys]]
x = 120.0
y = 10.0
[[world.buoys]]
x = 140.0
y = 20.0
"""


def world_of(text: str = OPEN) -> CanalWorld:
    w = CanalWorld(parse_scenario(text).config)
    w.reset(0)
    return w


def run_for(w: CanalWorld, seconds: float, t0: int = 0) -> int:
    t = t0
    if w.t_ns is None:
        w.step(t, DT)
    for _ in range(round(seconds * 1e9 / DT)):
        t += DT
        w.step(t, DT)
    return t


def test_speed_follows_command_with_a_first_order_lag() -> None:
    w = world_of()
    w.boat.cmd_speed = 2.0
    run_for(w, 1.0)  # tau = 1 s: 63 % of the step after one time constant
    assert w.boat.speed == pytest.approx(2.0 * (1 - math.exp(-1)), rel=1e-6)
    run_for(w, 9.0, 1_000_000_000)
    assert w.boat.speed == pytest.approx(2.0, abs=1e-3)
    assert w.boat.x == pytest.approx(5.0 + 2.0 * 10 - 2.0 * (1 - math.exp(-10)), abs=0.05)


def test_speed_and_turn_rate_are_limited() -> None:
    w = world_of()
    w.boat.cmd_speed = 10.0
    w.boat.cmd_turn = 5.0
    run_for(w, 8.0)
    assert w.boat.speed == pytest.approx(3.0, abs=1e-2)
    assert w.boat.yaw_rate == pytest.approx(math.radians(30), abs=1e-3)


def test_no_steerage_at_very_low_speed() -> None:
    w = world_of()
    w.boat.cmd_speed = 0.1  # below min_steer_speed_mps = 0.2
    w.boat.cmd_turn = 0.5
    run_for(w, 5.0)
    assert w.boat.yaw_rate == 0.0 and w.boat.heading == 0.0
    w.boat.cmd_speed = 1.0
    run_for(w, 5.0, 5_000_000_000)
    assert w.boat.yaw_rate > 0.4


def test_current_carries_the_boat() -> None:
    w = world_of(OPEN.replace("[world]", "[world]\ncurrent = { vx = -0.5, vy = 0.25 }"))
    run_for(w, 4.0)
    assert (w.boat.x, w.boat.y) == pytest.approx((5.0 - 2.0, 15.0 + 1.0), abs=1e-6)
    assert w.metrics()["path_length_m"] == pytest.approx(math.hypot(2.0, 1.0), abs=1e-6)


def test_collision_with_a_rock_is_counted_once_and_stops_the_boat() -> None:
    w = world_of(OPEN + "[[world.obstacles]]\nname = 'rock'\nx = 20.0\ny = 15.0\nradius = 1.5\n")
    w.boat.cmd_speed = 2.0
    run_for(w, 12.0)
    m = w.metrics()
    assert m["collisions"] == 1 and w.contacts[0][1] == "rock"
    assert m["min_clearance_m"] == 0.0
    assert w.boat.x <= 20.0 - 2.5 + 1e-9  # pushed back out of the rock


def test_bank_collision_and_clearance() -> None:
    w = world_of(OPEN.replace("heading_deg = 0.0", "heading_deg = -90.0"))
    assert w.metrics()["min_clearance_m"] == pytest.approx(14.0)
    w.boat.cmd_speed = 1.0
    run_for(w, 20.0)
    assert w.metrics()["collisions"] == 1 and w.contacts[0][1] == "bank_right"
    assert w.boat.y == pytest.approx(1.0)


def test_buoys_count_in_order_and_skipped_ones_are_missed() -> None:
    w = world_of()
    w.step(0, DT)
    w.boat.x, w.boat.y = 99.0, 15.0
    w.step(DT, DT)
    assert (w.buoys_passed, w.buoys_skipped, w.next_buoy) == (1, 0, 1)
    w.boat.x, w.boat.y = 140.0, 19.0  # buoy 2 reached before buoy 1
    w.step(2 * DT, DT)
    assert (w.buoys_passed, w.buoys_skipped, w.next_buoy) == (2, 1, 3)
    w.boat.x, w.boat.y = 120.0, 10.0  # going back to buoy 1 no longer counts
    w.step(3 * DT, DT)
    m = w.metrics()
    assert (m["buoys_passed"], m["buoys_total"], m["buoys_missed"]) == (2, 3, 1)


def test_docking_needs_the_berth_and_low_speed_then_done_after_hold() -> None:
    w = world_of()
    w.step(0, DT)
    w.boat.x, w.boat.y, w.boat.speed = 195.0, 15.0, 1.0
    w.step(DT, DT)
    assert not w.metrics()["docked"]
    w.boat.speed = 0.1
    w.step(2 * DT, DT)
    assert w.metrics()["docked"] and w.metrics()["time_to_finish_s"] == 0.02
    assert not w.done()
    run_for(w, 1.0, 2 * DT)
    assert w.done()


def test_snapshot_every_100_ms_and_json_able() -> None:
    w = world_of(load_scenario("default").text)
    snaps = []
    for i in range(100):
        w.step(i * DT, DT)
        s = w.snapshot(i * DT)
        if s is not None:
            snaps.append(s)
    assert len(snaps) == 10
    json.dumps(snaps)
    assert set(snaps[0]) == {"boat", "movers", "buoys_passed"}
    assert set(snaps[0]["boat"]) == {"x", "y", "heading", "speed", "yaw_rate"}
    assert {m["name"] for m in snaps[0]["movers"]} == {"ferry", "barge"}
    geo = w.geometry()
    json.dumps(geo)
    assert geo["canal"] == {"length_m": 200.0, "width_m": 30.0}
    assert len(geo["banks"]) == 2 and len(geo["buoys"]) == 7
    assert [o["moving"] for o in geo["obstacles"]].count(True) == 2
    assert set(geo["dock"]) == {"x", "y", "radius"}


def test_moving_craft_turns_back_at_the_bank() -> None:
    w = world_of(load_scenario("default").text)
    ferry = next(m for m in w.movers if m.name == "ferry")
    run_for(w, 60.0)
    assert ferry.vy < 0 and 2.0 <= ferry.y <= 28.0


def sensors_of(text: str = OPEN) -> tuple[CanalWorld, dict[str, Any]]:
    setup = build(parse_scenario(text))
    setup.world.reset(7)
    return setup.world, setup.agent.sensors


def test_camera_sees_buoys_in_its_field_of_view_only() -> None:
    quiet = "[sensors.camera]\np_detect = 1.0\nbearing_noise_deg = 0.0\nrange_noise_frac = 0.0\n"
    w, sensors = sensors_of(quiet + "range_m = 200.0\ndock_range_m = 200.0\n" + OPEN)
    cam = sensors["camera"]
    seen: dict[str, list[float]] = {}
    for _ in range(200):
        data = cam.sample(0)
        assert data["count"] == len(data["color"]) == len(data["range"]) == len(data["size"])
        for c, r, b, size in zip(
            data["color"], data["range"], data["bearing"], data["size"], strict=True
        ):
            seen.setdefault(c, []).append(r)
            assert abs(b) <= math.radians(50)
            assert size == pytest.approx(2 * math.atan2(0.5 if c != "yellow" else 1.5, r))
    # three buoys (95, ~115.1, ~135.4 m) and the dock (190 m), nearer ones seen more often
    assert sorted(set(seen["red"])) == pytest.approx([95.0, math.hypot(115, 5), math.hypot(135, 5)])
    assert seen["yellow"][0] == pytest.approx(190.0)
    assert seen["red"].count(95.0) > len(seen["yellow"]) > 0
    w.boat.heading = math.pi  # looking back up the canal: nothing
    assert cam.sample(0)["count"] == 0


def test_sonar_ranges_to_bank_and_rock() -> None:
    text = OPEN.replace("[world]", "[sensors.sonar]\nnoise_m = 0.0\ndropout = 0.0\n[world]")
    text += "[[world.obstacles]]\nname = 'rock'\nx = 15.0\ny = 15.0\nradius = 2.0\n"
    _, sensors = sensors_of(text)
    data = sensors["sonar"].sample(0)
    angles, ranges = data["angles"], data["ranges"]
    assert len(angles) == len(ranges) == 19
    mid = angles.index(0.0)
    assert ranges[mid] == pytest.approx(8.0)  # rock surface 10 - 2 m ahead
    assert ranges[0] == pytest.approx(15.0)  # right bank, abeam
    assert ranges[-1] == pytest.approx(15.0)  # left bank, abeam


def test_sensor_noise_depends_on_the_seed_only() -> None:
    def samples(seed: int) -> list[Mapping[str, Any]]:
        w, sensors = sensors_of()
        w.reset(seed)
        return [sensors[n].sample(0) for n in ("position", "camera", "sonar") for _ in range(3)]

    assert samples(3) == samples(3)
    assert samples(3) != samples(4)


# --------------------------------------------------------------------------- behaviors


def reading(sensor: str, **data: Any) -> Reading:
    return Reading(sensor, 0, data)


def sonar_reading(front: float, *, left: float = 20.0) -> Reading:
    angles = [math.radians(a) for a in range(-90, 91, 10)]
    ranges = [front if abs(a) < 0.2 else (left if a > 0 else 20.0) for a in angles]
    return reading("sonar", angles=angles, ranges=ranges)


def test_avoid_priority_rises_as_clearance_falls_and_overrides_when_imminent() -> None:
    spec = load_scenario("default").config.behaviors.avoid_obstacle
    b = AvoidObstacle("avoid_obstacle", spec, 0.5, 100.0, 2.0)
    b.setup()
    assert b.step(0, {"sonar": sonar_reading(15.0)}) is None
    prios = []
    for front in (9.0, 7.0, 5.0, 3.0):
        turn, speed = b.step(0, {"sonar": sonar_reading(front)}) or []
        assert turn.effector == "turn_rate" and speed.effector == "speed"
        prios.append(turn.priority)
        assert speed.value < 2.0
    assert prios == sorted(prios) and prios[-1] < 100.0
    turn, speed = b.step(0, {"sonar": sonar_reading(2.0)}) or []
    assert turn.priority == speed.priority == 100.0
    assert abs(turn.value) == pytest.approx(0.5) and speed.value == pytest.approx(0.8)


def test_avoid_turns_away_from_the_nearer_side() -> None:
    spec = load_scenario("default").config.behaviors.avoid_obstacle
    b = AvoidObstacle("avoid_obstacle", spec, 0.5, 100.0, 2.0)
    b.setup()
    (turn, _) = b.step(0, {"sonar": sonar_reading(20.0, left=4.0)}) or []
    assert turn.value < 0  # obstacle to port: turn to starboard


def test_track_buoy_steers_towards_the_buoy_then_lets_go() -> None:
    spec = load_scenario("default").config.behaviors.track_buoy
    b = TrackBuoy("track_buoy", spec, 0.5)
    b.setup()
    pos = reading("position", x=0.0, y=0.0, heading=0.0, speed=2.0)
    cam = reading("camera", count=1, bearing=[0.3], range=[20.0], size=[0.05], color=["green"])
    (vote,) = b.step(0, {"position": pos, "camera": cam}) or []
    assert vote.effector == "turn_rate" and vote.value > 0 and vote.priority == 30.0
    near = reading("position", x=20 * math.cos(0.3), y=20 * math.sin(0.3) - 1, heading=0.3, speed=2)
    empty = reading("camera", count=0, bearing=[], range=[], size=[], color=[])
    assert b.step(1, {"position": near, "camera": empty}) is None
    assert len(b.done) == 1
    # a blob too far to be surely the next buoy is not taken
    far = reading("camera", count=1, bearing=[0.0], range=[45.0], size=[0.02], color=["red"])
    assert b.step(2, {"position": pos, "camera": far}) is None


def test_wander_has_priority_zero() -> None:
    spec = load_scenario("default").config.behaviors.wander
    w = world_of()
    b = Wander("wander", spec, 0.5, w.rng)
    b.setup()
    votes = [v for t in range(20) for v in b.step(t, {})]
    assert {v.priority for v in votes} == {0.0}
    assert len({v.value for v in votes if v.effector == "turn_rate"}) > 5


def test_dock_takes_over_near_the_dock() -> None:
    spec = load_scenario("default").config.behaviors.dock
    b = Dock("dock", spec, 0.5, 100.0, 2.0)
    b.setup()
    pos = reading("position", x=170.0, y=15.0, heading=0.0, speed=2.0)
    cam = reading("camera", count=1, bearing=[0.0], range=[25.0], size=[0.1], color=["yellow"])
    turn, speed = b.step(0, {"position": pos, "camera": cam}) or []
    assert turn.effector == "turn_rate" and turn.priority == 60.0
    assert speed.priority == 60.0 and speed.value == pytest.approx(2.0)
    pos = reading("position", x=190.0, y=15.0, heading=0.0, speed=1.0)
    cam = reading("camera", count=1, bearing=[0.0], range=[5.0], size=[0.3], color=["yellow"])
    _turn, speed = b.step(1, {"position": pos, "camera": cam}) or []
    assert speed.priority == 100.0 and speed.value == pytest.approx(0.25 * 4.5)
    # a buoy seen nearer than the dock: not yet
    b.setup()
    cam = reading(
        "camera",
        count=2,
        bearing=[0.0, 0.1],
        range=[25.0, 10.0],
        size=[0, 0],
        color=["yellow", "red"],
    )
    assert b.step(2, {"position": pos, "camera": cam}) is None


def test_keep_in_canal_pushes_away_from_the_bank() -> None:
    spec = load_scenario("default").config.behaviors.keep_in_canal
    b = KeepInCanal("keep_in_canal", spec, 0.5, 30.0, 1.0)
    mid = reading("position", x=50.0, y=15.0, heading=0.0, speed=2.0)
    assert b.step(0, {"position": mid}) is None
    low = reading("position", x=50.0, y=4.0, heading=-0.3, speed=2.0)
    (vote,) = b.step(0, {"position": low}) or []
    assert vote.value > 0 and 0 < vote.priority <= 50.0
    high = reading("position", x=50.0, y=27.0, heading=math.pi, speed=2.0)
    (vote2,) = b.step(0, {"position": high}) or []
    assert vote2.value > 0  # heading -x near the left bank: turning left goes to -y
    lower = reading("position", x=50.0, y=2.5, heading=-0.3, speed=2.0)
    (vote3,) = b.step(0, {"position": lower}) or []
    assert vote3.priority > vote.priority


def test_time_to_finish_counts_from_the_first_step_under_a_wall_clock() -> None:
    w = world_of()
    t0 = 1_700_000_000_000_000_000  # epoch ns, as the runtime's wall clock gives
    w.step(t0, DT)
    w.boat.x, w.boat.y, w.boat.speed = 195.0, 15.0, 0.1
    w.step(t0 + 3 * DT, DT)
    assert w.metrics()["time_to_finish_s"] == pytest.approx(0.03)
