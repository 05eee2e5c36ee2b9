"""The simulation's compiled kernels against the plain Python they replace, bit for bit.

The reference functions below are the statements of ``world.py`` before the physics step was
compiled (and of ``sensors.py``'s sonar geometry), kept here as the specification; random
states, contacts and corner values included."""

from __future__ import annotations

import math
import random
import struct
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from bbs_replay.sim import CanalWorld, load_scenario, parse_scenario
from bbs_replay.sim import kernels as K  # noqa: N812


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


def same(a: float, b: float) -> bool:
    return bits(a) == bits(b) or (a != a and b != b)


def test_hypot_square_and_mod_are_pythons() -> None:
    from numba import njit

    @njit
    def square(x: float, two: float) -> float:
        return K.py_square(x, two)  # type: ignore[no-any-return]

    @njit
    def mod(x: float, y: float) -> float:
        return K.py_mod(x, y)  # type: ignore[no-any-return]

    r = random.Random(17)
    cases = [(0.0, 0.0), (-0.0, 5.0), (1e-310, 3e-310), (math.inf, math.nan), (math.nan, 1.0),
             (1e308, 1e308), (5e-324, 0.0), (-3.0, -4.0), (1e-200, 1e200)]  # fmt: skip
    for i in range(200_000):
        x = r.uniform(-300, 300) if i % 3 else r.gauss(0, 1) * 10 ** r.randint(-8, 8)
        y = r.uniform(-300, 300) if i % 2 else r.gauss(0, 1) * 10 ** r.randint(-8, 8)
        cases.append((x, y))
    for x, y in cases:
        assert same(K.py_hypot(x, y), math.hypot(x, y)), (x, y)
        if abs(x) < 1e150:  # (beyond, Python raises OverflowError and the kernel gives inf)
            assert same(square(x, 2.0), x**2), x
        if math.isfinite(x):
            assert same(mod(x, 2 * math.pi), x % (2 * math.pi)), x
            assert same(mod(x, -1.5), x % -1.5), x


# -- the reference: world.py's step before it was compiled -----------------------------------
def ref_step(w: Any, dt: float, a_speed: float, a_turn: float, t_ns: int) -> None:
    b = w.boat
    cmd_u = min(max(b.cmd_speed, 0.0), b.max_speed)
    u = b.speed
    if u <= b.steer_min:
        steer = 0.0
    elif u >= b.steer_full:
        steer = 1.0
    else:
        steer = (u - b.steer_min) / (b.steer_full - b.steer_min)
    cmd_r = min(max(b.cmd_turn, -b.max_turn), b.max_turn) * steer
    b.speed += a_speed * (cmd_u - b.speed)
    b.yaw_rate += a_turn * (cmd_r - b.yaw_rate)
    b.heading = (b.heading + b.yaw_rate * dt + math.pi) % (2 * math.pi) - math.pi
    cx, cy = w.current
    dx = (b.speed * math.cos(b.heading) + cx) * dt
    dy = (b.speed * math.sin(b.heading) + cy) * dt
    b.x += dx
    b.y += dy
    w.path_length += math.hypot(dx, dy)
    for m in w.movers:
        if not m.moving:
            continue
        m.x += m.vx * dt
        m.y += m.vy * dt
        r = m.radius
        if m.y < r or m.y > w.width - r:
            m.vy = -m.vy
            m.y = min(max(m.y, r), w.width - r)
        if m.x < r or m.x > w.length - r:
            m.vx = -m.vx
            m.x = min(max(m.x, r), w.length - r)
    ref_clearance(w, t_ns)
    bx, by = b.x, b.y
    d2 = w.pass_distance * w.pass_distance
    for j in range(w.next_buoy, len(w.buoys)):
        x, y = w.buoys[j]
        if (bx - x) ** 2 + (by - y) ** 2 <= d2:
            w.buoys_skipped += j - w.next_buoy
            w.buoys_passed += 1
            w.passes.append((t_ns, j))
            w.next_buoy = j + 1
            break
    d = w.dock
    if w.docked_at_ns is None and (
        math.hypot(b.x - d.x, b.y - d.y) <= d.radius and b.speed <= d.max_speed_mps
    ):
        w.docked_at_ns = t_ns


def ref_clearance(w: Any, t_ns: int) -> None:
    b = w.boat
    r = b.radius
    clear = min(b.y - r, w.width - b.y - r)
    touching = set()
    if b.y - r < 0.0:
        touching.add("bank_right")
        b.y = r
    elif b.y + r > w.width:
        touching.add("bank_left")
        b.y = w.width - r
    for m in w.movers:
        dx, dy = b.x - m.x, b.y - m.y
        d = math.hypot(dx, dy)
        c = d - r - m.radius
        clear = min(clear, c)
        if c < 0.0:
            touching.add(m.name)
            push = (r + m.radius) / d if d > 0 else 1.0
            b.x, b.y = m.x + dx * push, m.y + dy * push
    new = touching - w.in_contact
    if new:
        w.collisions += len(new)
        w.contacts.extend((t_ns, n) for n in sorted(new))
        b.speed = 0.0
        b.yaw_rate = 0.0
    w.in_contact = touching
    w.min_clearance = min(w.min_clearance, max(clear, 0.0))


def snapshot_of(w: Any) -> tuple[Any, ...]:
    b = w.boat
    return (
        tuple(bits(v) for v in (b.x, b.y, b.heading, b.speed, b.yaw_rate)),
        (bits(w.path_length), bits(w.min_clearance)),
        tuple((m.name, bits(m.x), bits(m.y), bits(m.vx), bits(m.vy)) for m in w.movers),
        (w.next_buoy, w.buoys_passed, w.buoys_skipped, w.collisions, w.docked_at_ns),
        tuple(w.contacts), tuple(w.passes), frozenset(w.in_contact),
    )


def reference_of(w: CanalWorld) -> Any:
    """A plain-Python copy of the world's state, stepped by ``ref_step``."""
    b = w.boat
    boat = SimpleNamespace(
        x=b.x, y=b.y, heading=b.heading, speed=b.speed, yaw_rate=b.yaw_rate,
        cmd_speed=b.cmd_speed, cmd_turn=b.cmd_turn, max_speed=b.max_speed,
        max_turn=b.max_turn, steer_min=b.steer_min, steer_full=b.steer_full, radius=b.radius,
    )  # fmt: skip
    movers = [
        SimpleNamespace(name=m.name, x=m.x, y=m.y, radius=m.radius, vx=m.vx, vy=m.vy,
                        moving=m.moving)
        for m in w.movers
    ]  # fmt: skip
    return SimpleNamespace(
        boat=boat, movers=movers, current=w.current, width=w.width, length=w.length,
        pass_distance=w.pass_distance, buoys=[(x, y) for x, y, _, _ in w.buoys], dock=w.dock,
        next_buoy=w.next_buoy, buoys_passed=w.buoys_passed, buoys_skipped=w.buoys_skipped,
        collisions=w.collisions, contacts=list(w.contacts), passes=list(w.passes),
        in_contact=set(w.in_contact), min_clearance=w.min_clearance,
        path_length=w.path_length, docked_at_ns=w.docked_at_ns,
    )  # fmt: skip


@pytest.mark.parametrize("scenario", ["default", "harder"])
def test_physics_step_is_the_python_step_bit_for_bit(scenario: str) -> None:
    """Random commands and random kicks of the boat (into the banks, the rocks, the movers,
    the buoys and the dock): the compiled step and the reference agree on every bit, with
    the skip of far obstacles the compiled form takes and the reference does not."""
    r = random.Random(scenario)
    w = CanalWorld(load_scenario(scenario).config)
    w.reset(0)
    dt_ns = 10_000_000
    w.step(0, dt_ns)
    ref = reference_of(w)
    dt = dt_ns / 1e9
    a_speed = 1.0 - math.exp(-dt / w.boat.tau_speed)
    a_turn = 1.0 - math.exp(-dt / w.boat.tau_turn)
    targets = [(m.x, m.y) for m in w.movers] + [(x, y) for x, y, _, _ in w.buoys]
    targets.append((w.dock.x, w.dock.y))
    for i in range(1, 20_000):
        if i % 50 == 0:  # a kick: somewhere interesting, or anywhere (banks included)
            if r.random() < 0.6:
                tx, ty = r.choice(targets)
                x, y = tx + r.uniform(-3, 3), ty + r.uniform(-3, 3)
            else:
                x, y = r.uniform(-2, w.length + 2), r.uniform(-2, w.width + 2)
            speed = r.choice([0.0, 0.1, r.uniform(0, 3)])
            for o in (w.boat, ref.boat):
                o.x, o.y, o.speed = x, y, speed
        if i % 7 == 0:
            cs, ct = r.uniform(-1, 4), r.uniform(-1, 1)
            for o in (w.boat, ref.boat):
                o.cmd_speed, o.cmd_turn = cs, ct
        t = i * dt_ns
        w.step(t, dt_ns)
        ref_step(ref, dt, a_speed, a_turn, t)
        assert snapshot_of(w) == snapshot_of(ref), i
    assert w.collisions > 10 and w.buoys_passed > 0


def test_a_mover_named_like_a_bank_is_still_one_contact() -> None:
    text = """
[world]
start = { x = 10.5, y = 4.0, heading_deg = -90.0 }
[[world.buoys]]
x = 100.0
y = 15.0
[[world.obstacles]]
name = "bank_right"
x = 10.0
y = 1.5
radius = 1.0
"""
    w = CanalWorld(parse_scenario(text).config)
    w.reset(0)
    w.boat.cmd_speed = 1.0
    t = 0
    for _ in range(500):
        w.step(t, 10_000_000)
        t += 10_000_000
    assert [n for _, n in w.contacts].count("bank_right") >= 1
    assert w.in_contact <= {"bank_right"}


def test_state_arrays_are_float64_and_counts_int64() -> None:
    w = CanalWorld(load_scenario("default").config)
    s, c = w._s, w._c
    assert s.dtype == np.float64 and c.dtype == np.int64 and s.shape == (K.N_STATE,)
    assert type(w.boat.x) is float and type(w.buoys_passed) is int


def test_the_compiled_random_stream_is_pythons() -> None:
    for seed in ("bbs-sim/0/sonar", 12345):
        r = random.Random(seed)
        mt, aux = K.rng_to_arrays(r.getstate())
        for i in range(3000):
            if i % 3 == 0:
                assert r.random() == K.py_random(mt), i
            else:
                assert same(r.gauss(0.0, 0.7), K.py_gauss(mt, aux, 0.0, 0.7)), i
        back = random.Random()
        back.setstate(K.rng_from_arrays(mt, aux))
        assert back.getstate() == r.getstate()


def test_a_stream_is_handed_between_python_and_the_kernels() -> None:
    w = CanalWorld(load_scenario("default").config)
    w.reset(3)
    plain = random.Random("bbs-sim/3/sonar")
    got = [w.rng("sonar").random()]
    mt, aux = w.compiled_rng("sonar")
    got += [K.py_random(mt), K.py_gauss(mt, aux, 0.0, 1.0)]
    got += [w.rng("sonar").gauss(0.0, 1.0), w.rng("sonar").random()]  # the cached second one
    mt, aux = w.compiled_rng("sonar")
    got.append(K.py_random(mt))
    want = [plain.random(), plain.random(), plain.gauss(0.0, 1.0), plain.gauss(0.0, 1.0),
            plain.random(), plain.random()]  # fmt: skip
    assert got == want


@pytest.mark.parametrize("scenario", ["default", "harder"])
def test_sonar_kernel_is_the_python_sonar_bit_for_bit(scenario: str) -> None:
    """Two worlds of one seed, the boat placed at random (near the rocks and movers often),
    one sampled by the kernel, the other by the plain statements: the same ranges, the same
    noise stream."""
    from bbs_replay.sim import build

    sc = load_scenario(scenario)
    a, b = build(sc, seed=5), build(sc, seed=5)
    a.world.reset(5)
    b.world.reset(5)
    sa, sb = a.agent.sensors["sonar"], b.agent.sensors["sonar"]
    r = random.Random(scenario)
    w = a.world
    targets = [(m.x, m.y) for m in w.movers]
    for i in range(3000):
        if r.random() < 0.7:
            tx, ty = r.choice(targets)
            x, y = tx + r.uniform(-12, 12), ty + r.uniform(-12, 12)
        else:
            x, y = r.uniform(0, w.length), r.uniform(0, w.width)
        h = r.uniform(-math.pi, math.pi)
        for world in (a.world, b.world):
            world.boat.x, world.boat.y, world.boat.heading = x, y, h
        got = sa.sample(i)
        want = sb.sample_python(i)  # type: ignore[attr-defined]
        assert got["angles"] == want["angles"]
        assert [bits(v) for v in got["ranges"]] == [bits(v) for v in want["ranges"]], i
        assert all(type(v) is float for v in got["ranges"])


@pytest.mark.parametrize("sensor", ["camera", "position"])
def test_camera_and_position_kernels_are_the_python_sensors(sensor: str) -> None:
    """As the sonar's: random poses (often among the buoys and near the dock), the kernel
    against the plain statements, every field's bits and types."""
    from bbs_replay.sim import build

    sc = load_scenario("default")
    a, b = build(sc, seed=11), build(sc, seed=11)
    a.world.reset(11)
    b.world.reset(11)
    sa, sb = a.agent.sensors[sensor], b.agent.sensors[sensor]
    r = random.Random(sensor)
    w = a.world
    targets = [(x, y) for x, y, _, _ in w.buoys] + [(w.dock.x, w.dock.y)]
    blobs = 0
    for i in range(3000):
        if r.random() < 0.7:
            tx, ty = r.choice(targets)
            x, y = tx + r.uniform(-25, 5), ty + r.uniform(-8, 8)
        else:
            x, y = r.uniform(0, w.length), r.uniform(0, w.width)
        h = r.uniform(-math.pi, math.pi) if r.random() < 0.5 else r.gauss(0.0, 0.3)
        u = r.choice([0.0, r.uniform(0, 3)])
        for world in (a.world, b.world):
            world.boat.x, world.boat.y, world.boat.heading, world.boat.speed = x, y, h, u
        got, want = sa.sample(i), sb.sample_python(i)  # type: ignore[attr-defined]
        blobs += got.get("count", 0)
        assert list(got) == list(want)
        for key in want:
            g, v = got[key], want[key]
            if isinstance(v, list):
                assert [type(e) for e in g] == [type(e) for e in v], key
                assert [bits(e) if type(e) is float else e for e in g] == [
                    bits(e) if type(e) is float else e for e in v
                ], (i, key)
            else:
                assert type(g) is type(v) and (bits(g) == bits(v) if type(v) is float
                                               else g == v), (i, key)  # fmt: skip
    assert sensor != "camera" or blobs > 1000


def test_avoid_obstacles_beam_pass_is_the_python_pass() -> None:
    from bbs_replay.sim import build

    setup = build(load_scenario("default"))
    b = setup.agent.behaviors["avoid_obstacle"]
    sonar = setup.agent.sensors["sonar"]
    angles = list(sonar.angles)  # type: ignore[attr-defined]
    r = random.Random(3)
    safe = b.spec.safe_m  # type: ignore[attr-defined]
    thirty = math.radians(30)
    for n in range(5000):
        fan = angles if n % 3 else [r.uniform(-1.5, 1.5) for _ in angles] + [0.0, -0.0, 1e-10]
        ranges = [r.choice([safe, safe * 2.5, r.uniform(0, safe), 0.0, r.uniform(0, 30)])
                  for _ in fan]  # fmt: skip
        weights = [r.uniform(0.2, 1.0) for _ in fan]
        got = K.sonar_threat(np.array(fan), np.array(ranges), np.array(weights), safe, thirty)
        want = b.threat_python(fan, ranges, weights)  # type: ignore[attr-defined]
        assert [bits(v) for v in got] == [bits(v) for v in want], n
