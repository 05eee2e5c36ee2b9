"""The canal world: banks, buoys, rocks, moving craft, a dock, a current, and the boat.

Coordinates in metres: the canal runs along x from 0 to ``length_m``; the right bank (seen
from a boat heading +x) is the line y=0, the left bank y=``width_m``. Headings are radians
counter-clockwise from +x; a positive turn rate turns left.

The world follows the runtime's ``World`` protocol: ``reset(seed)``, ``step(t_ns, dt_ns)``
(brings the world to ``t_ns``; the first call only sets the clock), ``done()``,
``snapshot(t_ns)`` and ``metrics()``. Sensors read the world's ground truth and draw their
noise from :meth:`rng`, generators seeded by the run seed and the sensor's name alone.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Any

from ..timeutil import NS_PER_S, hz
from .scenario import Config, ObstacleSpec


@dataclass(slots=True)
class Mover:
    """An obstacle's state: rocks have zero velocity."""

    name: str
    x: float
    y: float
    radius: float
    vx: float
    vy: float
    moving: bool

    @classmethod
    def of(cls, o: ObstacleSpec) -> Mover:
        return cls(o.name, o.x, o.y, o.radius, o.vx, o.vy, o.vx != 0.0 or o.vy != 0.0)


class Boat:
    """A small surface vessel: state (x, y, heading, speed, yaw_rate).

    Speed through the water follows the commanded speed with a first-order lag
    (``speed_tau_s``); the yaw rate follows the commanded turn rate times the steerage
    factor, 0 below ``min_steer_speed_mps`` rising linearly to 1 at ``full_steer_speed_mps``,
    with lag ``turn_tau_s``. The boat moves along its heading at its speed, plus the current.
    """

    __slots__ = (
        "cmd_speed",
        "cmd_turn",
        "heading",
        "max_speed",
        "max_turn",
        "radius",
        "spec",
        "speed",
        "steer_full",
        "steer_min",
        "tau_speed",
        "tau_turn",
        "x",
        "y",
        "yaw_rate",
    )

    def __init__(self, config: Config) -> None:
        b = config.boat
        self.spec = config
        self.radius = b.radius_m
        self.max_speed = b.max_speed_mps
        self.max_turn = math.radians(b.max_turn_rate_dps)
        self.tau_speed = b.speed_tau_s
        self.tau_turn = b.turn_tau_s
        self.steer_min = b.min_steer_speed_mps
        self.steer_full = b.full_steer_speed_mps
        self.reset()

    def reset(self) -> None:
        s = self.spec.world.start
        self.x, self.y = s.x, s.y
        self.heading = math.radians(s.heading_deg)
        self.speed = s.speed_mps
        self.yaw_rate = 0.0
        self.cmd_speed = 0.0
        self.cmd_turn = 0.0

    def steerage(self) -> float:
        u = self.speed
        if u <= self.steer_min:
            return 0.0
        if u >= self.steer_full:
            return 1.0
        return (u - self.steer_min) / (self.steer_full - self.steer_min)

    def integrate(self, dt: float, a_speed: float, a_turn: float) -> None:
        """One step of ``dt`` s; ``a_*`` are the lags' exact discrete gains 1-exp(-dt/tau)."""
        cmd_u = min(max(self.cmd_speed, 0.0), self.max_speed)
        cmd_r = min(max(self.cmd_turn, -self.max_turn), self.max_turn) * self.steerage()
        self.speed += a_speed * (cmd_u - self.speed)
        self.yaw_rate += a_turn * (cmd_r - self.yaw_rate)
        self.heading = (self.heading + self.yaw_rate * dt + math.pi) % (2 * math.pi) - math.pi


class CanalWorld:
    """The boat-and-buoys world of the seed's Player/Stage demo."""

    def __init__(self, config: Config) -> None:
        self.config = config
        w = config.world
        self.length = w.length_m
        self.width = w.width_m
        self.pass_distance = w.pass_distance_m
        self.current = (w.current.vx, w.current.vy)
        self.buoys = [(b.x, b.y, b.color, b.radius) for b in w.buoys]
        self.dock = w.dock
        self.boat = Boat(config)
        self.snapshot_period_ns = hz(config.scenario.snapshot_hz)
        self.movers: list[Mover] = []
        self._rngs: dict[str, random.Random] = {}
        self.seed = 0
        self.reset(0)

    # -- the World protocol
    def reset(self, seed: int) -> None:
        self.seed = seed
        self._rngs = {}
        self.boat.reset()
        self.movers = [Mover.of(o) for o in self.config.world.obstacles]
        # whether a physics step has obstacles to move (a mover's ``moving`` never changes)
        self._any_moving = any(m.moving for m in self.movers)
        self.t_ns: int | None = None
        self.t0_ns = 0  # the first step's time: run start (epoch ns under a wall clock)
        self._dt_ns = 0
        self._a_speed = self._a_turn = 0.0
        self.next_buoy = 0
        self.buoys_passed = 0
        self.buoys_skipped = 0
        self.collisions = 0
        self.contacts: list[tuple[int, str]] = []  # (t_ns, what) of each collision
        self.passes: list[tuple[int, int]] = []  # (t_ns, buoy index) of each pass
        self.in_contact: set[str] = set()
        self.min_clearance = math.inf
        self.path_length = 0.0
        self.docked_at_ns: int | None = None
        self._next_snapshot_ns = 0
        self._update_clearance()

    def rng(self, name: str) -> random.Random:
        """The generator for ``name`` in this run: seeded by (run seed, name) only."""
        r = self._rngs.get(name)
        if r is None:
            r = self._rngs[name] = random.Random(f"bbs-sim/{self.seed}/{name}")
        return r

    def step(self, t_ns: int, dt_ns: int) -> None:
        if self.t_ns is None:
            self.t_ns = self.t0_ns = t_ns
            return
        dt_ns = t_ns - self.t_ns
        self.t_ns = t_ns
        if dt_ns <= 0:
            return
        dt = dt_ns / NS_PER_S
        if dt_ns != self._dt_ns:
            self._dt_ns = dt_ns
            self._a_speed = 1.0 - math.exp(-dt / self.boat.tau_speed)
            self._a_turn = 1.0 - math.exp(-dt / self.boat.tau_turn)
        boat = self.boat
        boat.integrate(dt, self._a_speed, self._a_turn)
        cx, cy = self.current
        speed, heading = boat.speed, boat.heading
        dx = (speed * math.cos(heading) + cx) * dt
        dy = (speed * math.sin(heading) + cy) * dt
        boat.x += dx
        boat.y += dy
        self.path_length += math.hypot(dx, dy)
        if self._any_moving:
            self._move_obstacles(dt)
        self._update_clearance()
        self._update_buoys()
        self._update_dock(t_ns)

    def done(self) -> bool:
        d = self.docked_at_ns
        return d is not None and self.t_ns is not None and self.t_ns - d >= self._hold_ns

    @property
    def _hold_ns(self) -> int:
        return round(self.dock.hold_s * NS_PER_S)

    def snapshot(self, t_ns: int) -> dict[str, Any] | None:
        if t_ns < self._next_snapshot_ns:
            return None
        self._next_snapshot_ns = t_ns + self.snapshot_period_ns
        b = self.boat
        return {
            "boat": {
                "x": b.x,
                "y": b.y,
                "heading": b.heading,
                "speed": b.speed,
                "yaw_rate": b.yaw_rate,
            },
            "movers": [
                {"name": m.name, "x": m.x, "y": m.y, "radius": m.radius}
                for m in self.movers
                if m.moving
            ],
            "buoys_passed": self.buoys_passed,
        }

    def metrics(self) -> dict[str, Any]:
        """The mission metrics of the run so far (``docs/simulation.md``)."""
        docked = self.docked_at_ns is not None
        return {
            "buoys_passed": self.buoys_passed,
            "buoys_total": len(self.buoys),
            "buoys_missed": len(self.buoys) - self.buoys_passed,
            "collisions": self.collisions,
            "min_clearance_m": round(self.min_clearance, 6),
            "docked": docked,
            "time_to_finish_s": (
                round((self.docked_at_ns - self.t0_ns) / NS_PER_S, 6)
                if self.docked_at_ns is not None
                else None
            ),
            "path_length_m": round(self.path_length, 6),
        }

    def geometry(self) -> dict[str, Any]:
        """The static ground truth, JSON-able, for the log."""
        length, width = self.length, self.width
        return {
            "canal": {"length_m": length, "width_m": width},
            "banks": [[[0.0, 0.0], [length, 0.0]], [[0.0, width], [length, width]]],
            "buoys": [{"x": x, "y": y, "color": c, "radius": r} for x, y, c, r in self.buoys],
            "obstacles": [
                {
                    "name": o.name,
                    "x": o.x,
                    "y": o.y,
                    "radius": o.radius,
                    "moving": bool(o.vx or o.vy),
                }
                for o in self.config.world.obstacles
            ],
            "dock": {"x": self.dock.x, "y": self.dock.y, "radius": self.dock.radius},
        }

    # -- internals
    def _move_obstacles(self, dt: float) -> None:
        for m in self.movers:
            if not m.moving:
                continue
            m.x += m.vx * dt
            m.y += m.vy * dt
            r = m.radius
            if m.y < r or m.y > self.width - r:
                m.vy = -m.vy
                m.y = min(max(m.y, r), self.width - r)
            if m.x < r or m.x > self.length - r:
                m.vx = -m.vx
                m.x = min(max(m.x, r), self.length - r)

    def _update_clearance(self) -> None:
        """Clearance of the hull to the banks and obstacles; a new contact is a collision,
        after which the boat is pushed back out and stopped.

        Runs at every physics step, so it is written with locals and without building a set
        when nothing touches (the common case); the arithmetic is the plain one, operation
        for operation, so that a run's bytes do not depend on this form."""
        b = self.boat
        r = b.radius
        by = b.y
        width = self.width
        a, c = by - r, width - by - r
        clear = c if c < a else a  # min(a, c): the same float, NaN too
        touching: set[str] | None = None
        if by - r < 0.0:
            touching = {"bank_right"}
            b.y = r
        elif by + r > width:
            touching = {"bank_left"}
            b.y = width - r
        hypot = math.hypot
        for m in self.movers:
            bx, by = b.x, b.y
            dx, dy = bx - m.x, by - m.y
            # a mover farther along the canal than the clearance so far by a metre (far
            # above rounding) is neither the nearest thing nor touching: skip its hypot
            reach = r + m.radius + 1.0
            if (dx > reach or -dx > reach) and (dx > clear + reach or -dx > clear + reach):
                continue
            d = hypot(dx, dy)
            c = d - r - m.radius
            if c < clear:
                clear = c
            if c < 0.0:
                if touching is None:
                    touching = set()
                touching.add(m.name)
                push = (r + m.radius) / d if d > 0 else 1.0
                b.x, b.y = m.x + dx * push, m.y + dy * push
        if touching is None:
            if self.in_contact:
                self.in_contact = set()
            if clear < 0.0:
                clear = 0.0
            if clear < self.min_clearance:
                self.min_clearance = clear
            return
        if touching:
            new = touching - self.in_contact
            if new:
                self.collisions += len(new)
                self.contacts.extend((self.t_ns or 0, n) for n in sorted(new))
                b.speed = 0.0
                b.yaw_rate = 0.0
        self.in_contact = touching
        self.min_clearance = min(self.min_clearance, max(clear, 0.0))

    def _update_buoys(self) -> None:
        """Buoy ``j >= next`` reached within ``pass_distance_m``: passed; any skipped ones
        before it are missed for good (the course is the list order)."""
        b = self.boat
        bx, by = b.x, b.y
        d2 = self.pass_distance * self.pass_distance
        reach = self.pass_distance + 1.0  # a buoy farther along x than this is not reached
        buoys = self.buoys
        for j in range(self.next_buoy, len(buoys)):
            x, y, _, _ = buoys[j]
            if bx - x > reach or x - bx > reach:
                continue
            if (bx - x) ** 2 + (by - y) ** 2 <= d2:
                self.buoys_skipped += j - self.next_buoy
                self.buoys_passed += 1
                self.passes.append((self.t_ns or 0, j))
                self.next_buoy = j + 1
                break

    def _update_dock(self, t_ns: int) -> None:
        if self.docked_at_ns is not None:
            return
        b = self.boat
        d = self.dock
        if math.hypot(b.x - d.x, b.y - d.y) <= d.radius and b.speed <= d.max_speed_mps:
            self.docked_at_ns = t_ns

    # -- for sensors
    def obstacles_now(self) -> list[Mover]:
        return self.movers
