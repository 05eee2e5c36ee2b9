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
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..timeutil import NS_PER_S, hz
from . import kernels as K  # noqa: N812 - the layout's names, short
from .scenario import Config, ObstacleSpec


def _state_property(i: int, doc: str) -> Any:
    """An attribute kept in a state array's slot ``i`` (read as a Python float)."""

    def get(self: Any) -> float:
        return self._s.item(i)  # type: ignore[no-any-return]

    def set_(self: Any, value: float) -> None:
        self._s[i] = value

    return property(get, set_, doc=doc)


class Mover:
    """An obstacle's state: rocks have zero velocity. Its position and velocity are row
    ``j`` of the world's movers array, which the compiled physics step moves."""

    __slots__ = ("_j", "_m", "name")

    def __init__(self, name: str, table: np.ndarray, j: int) -> None:
        self.name, self._m, self._j = name, table, j

    @classmethod
    def table(cls, obstacles: Sequence[ObstacleSpec]) -> tuple[np.ndarray, list[Mover]]:
        """The movers array of ``obstacles`` (rows x, y, radius, vx, vy, moving) and one
        ``Mover`` per row."""
        m = np.zeros((len(obstacles), 6), dtype=np.float64)
        for j, o in enumerate(obstacles):
            m[j] = (o.x, o.y, o.radius, o.vx, o.vy, 1.0 if (o.vx != 0.0 or o.vy != 0.0) else 0.0)
        return m, [cls(o.name, m, j) for j, o in enumerate(obstacles)]

    def _get(self, k: int) -> float:
        return self._m.item(self._j, k)  # type: ignore[no-any-return]

    def _set(self, k: int, value: float) -> None:
        self._m[self._j, k] = value

    x = property(lambda self: self._get(K.MX), lambda self, v: self._set(K.MX, v))
    y = property(lambda self: self._get(K.MY), lambda self, v: self._set(K.MY, v))
    radius = property(lambda self: self._get(K.MR), lambda self, v: self._set(K.MR, v))
    vx = property(lambda self: self._get(K.MVX), lambda self, v: self._set(K.MVX, v))
    vy = property(lambda self: self._get(K.MVY), lambda self, v: self._set(K.MVY, v))

    @property
    def moving(self) -> bool:
        return self._get(K.MMOVING) != 0.0

    def __repr__(self) -> str:
        return (f"Mover({self.name!r}, x={self.x!r}, y={self.y!r}, radius={self.radius!r}, "
                f"vx={self.vx!r}, vy={self.vy!r})")  # fmt: skip


class Boat:
    """A small surface vessel: state (x, y, heading, speed, yaw_rate).

    Speed through the water follows the commanded speed with a first-order lag
    (``speed_tau_s``); the yaw rate follows the commanded turn rate times the steerage
    factor, 0 below ``min_steer_speed_mps`` rising linearly to 1 at ``full_steer_speed_mps``,
    with lag ``turn_tau_s``. The boat moves along its heading at its speed, plus the current.

    The state and the commands live in the world's state array (``kernels.py``'s layout),
    which the compiled physics step updates; the attributes read and write it.
    """

    __slots__ = (
        "_s",
        "max_speed",
        "max_turn",
        "radius",
        "spec",
        "steer_full",
        "steer_min",
        "tau_speed",
        "tau_turn",
    )

    x = _state_property(K.X, "m along the canal")
    y = _state_property(K.Y, "m across the canal, from the right bank")
    heading = _state_property(K.HEADING, "rad, counter-clockwise from +x, in [-pi, pi)")
    speed = _state_property(K.SPEED, "m/s through the water")
    yaw_rate = _state_property(K.YAW, "rad/s")
    cmd_speed = _state_property(K.CMD_SPEED, "the speed effector's last output")
    cmd_turn = _state_property(K.CMD_TURN, "the turn-rate effector's last output")

    def __init__(self, config: Config, state: np.ndarray | None = None) -> None:
        b = config.boat
        self._s = K.new_state()[0] if state is None else state
        self.spec = config
        self.radius = b.radius_m
        self.max_speed = b.max_speed_mps
        self.max_turn = math.radians(b.max_turn_rate_dps)
        self.tau_speed = b.speed_tau_s
        self.tau_turn = b.turn_tau_s
        self.steer_min = b.min_steer_speed_mps
        self.steer_full = b.full_steer_speed_mps
        s = self._s
        s[K.MAX_SPEED], s[K.MAX_TURN], s[K.RADIUS] = self.max_speed, self.max_turn, self.radius
        s[K.STEER_MIN], s[K.STEER_FULL] = self.steer_min, self.steer_full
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
        u: float = self.speed
        if u <= self.steer_min:
            return 0.0
        if u >= self.steer_full:
            return 1.0
        return (u - self.steer_min) / (self.steer_full - self.steer_min)

    def integrate(self, dt: float, a_speed: float, a_turn: float) -> None:
        """One step of ``dt`` s; ``a_*`` are the lags' exact discrete gains 1-exp(-dt/tau).
        (The world's step runs the compiled form of these statements, ``kernels.py``.)"""
        cmd_u = min(max(self.cmd_speed, 0.0), self.max_speed)
        cmd_r = min(max(self.cmd_turn, -self.max_turn), self.max_turn) * self.steerage()
        self.speed += a_speed * (cmd_u - self.speed)
        self.yaw_rate += a_turn * (cmd_r - self.yaw_rate)
        self.heading = (self.heading + self.yaw_rate * dt + math.pi) % (2 * math.pi) - math.pi


def _count_property(i: int, doc: str) -> Any:
    """An attribute kept in the world's counts array, slot ``i``."""

    def get(self: Any) -> int:
        return self._c.item(i)  # type: ignore[no-any-return]

    def set_(self: Any, value: int) -> None:
        self._c[i] = value

    return property(get, set_, doc=doc)


class CanalWorld:
    """The boat-and-buoys world of the seed's Player/Stage demo.

    The physics step is compiled (``kernels.physics_step``, the same floats as the plain
    Python it replaces): the boat's and the world's scalars live in one float64 array
    (``_s``), the counters in an int64 one (``_c``), the movers in a table (``_m``); the
    attributes below read and write them. Contacts, passes and docking, rare, are kept in
    Python from the step's flags.
    """

    next_buoy = _count_property(K.NEXT_BUOY, "the index of the next buoy of the course")
    buoys_passed = _count_property(K.PASSED, "buoys passed so far")
    buoys_skipped = _count_property(K.SKIPPED, "buoys left behind unpassed")
    min_clearance = _state_property(K.MIN_CLEAR, "the hull's least clearance so far, m")
    path_length = _state_property(K.PATH, "m travelled, with the current")

    def __init__(self, config: Config) -> None:
        self.config = config
        w = config.world
        self.length = w.length_m
        self.width = w.width_m
        self.pass_distance = w.pass_distance_m
        self.current = (w.current.vx, w.current.vy)
        self.buoys = [(b.x, b.y, b.color, b.radius) for b in w.buoys]
        self._b = np.array([(b.x, b.y) for b in w.buoys], dtype=np.float64).reshape(-1, 2)
        self.dock = w.dock
        self._s, self._c = K.new_state()
        self.boat = Boat(config, self._s)
        self.snapshot_period_ns = hz(config.scenario.snapshot_hz)
        self.movers: list[Mover] = []
        self._m = np.zeros((0, 6), dtype=np.float64)
        self._rngs: dict[str, random.Random] = {}
        self._compiled_rngs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.seed = 0
        self.reset(0)

    @property
    def docked_at_ns(self) -> int | None:
        return self._docked_at_ns

    @docked_at_ns.setter
    def docked_at_ns(self, t_ns: int | None) -> None:
        self._docked_at_ns = t_ns
        self._c[K.DOCKED] = t_ns is not None

    # -- the World protocol
    def reset(self, seed: int) -> None:
        self.seed = seed
        self._rngs = {}
        self._compiled_rngs = {}
        self.boat.reset()
        s, c = self._s, self._c
        s[K.WIDTH], s[K.LENGTH], s[K.PASS_D] = self.width, self.length, self.pass_distance
        s[K.CUR_X], s[K.CUR_Y] = self.current
        d = self.dock
        s[K.DOCK_X], s[K.DOCK_Y], s[K.DOCK_R], s[K.DOCK_V] = d.x, d.y, d.radius, d.max_speed_mps
        c[:] = 0
        self._m, self.movers = Mover.table(self.config.world.obstacles)
        # touching[0], [1]: the right and left bank; [2 + j]: mover j (see kernels.clearance)
        self._touch = np.zeros(2 + len(self.movers), dtype=np.bool_)
        self._touch_names = ["bank_right", "bank_left", *(m.name for m in self.movers)]
        # whether a physics step has obstacles to move (a mover's ``moving`` never changes)
        c[K.ANY_MOVING] = any(m.moving for m in self.movers)
        self.t_ns: int | None = None
        self.t0_ns = 0  # the first step's time: run start (epoch ns under a wall clock)
        self._dt_ns = 0
        self._a_speed = self._a_turn = 0.0
        self.collisions = 0
        self.contacts: list[tuple[int, str]] = []  # (t_ns, what) of each collision
        self.passes: list[tuple[int, int]] = []  # (t_ns, buoy index) of each pass
        self.in_contact: set[str] = set()
        self.min_clearance = math.inf
        self.path_length = 0.0
        self.docked_at_ns = None
        self._next_snapshot_ns = 0
        self._update_clearance()

    def rng(self, name: str) -> random.Random:
        """The generator for ``name`` in this run: seeded by (run seed, name) only."""
        r = self._rngs.get(name)
        if r is None:
            r = self._rngs[name] = random.Random(f"bbs-sim/{self.seed}/{name}")
        handed = self._compiled_rngs.pop(name, None)
        if handed is not None:  # the kernels drew from it last: take their state back
            r.setstate(K.rng_from_arrays(*handed))
        return r

    def compiled_rng(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """The generator for ``name`` as the kernels' arrays (``kernels.py``): the same
        stream as :meth:`rng`'s, handed over (either side may draw next)."""
        handed = self._compiled_rngs.get(name)
        if handed is None:
            handed = K.rng_to_arrays(self.rng(name).getstate())
            self._compiled_rngs[name] = handed
        return handed

    @property
    def state_array(self) -> np.ndarray:
        """The boat's and the world's scalars (``kernels.py``'s layout), for compiled sensors."""
        return self._s

    @property
    def mover_table(self) -> np.ndarray:
        """The movers' rows (``kernels.py``'s layout), for compiled sensors."""
        return self._m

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
        # the boat, its motion with the current, the movers, the clearance, the buoys and the
        # dock, compiled; what is left (contacts, a pass, docking) comes back as flags
        flags = K.physics_step(
            self._s, self._c, self._m, self._b, self._touch, dt, self._a_speed, self._a_turn
        )
        if flags:
            self._after_step(flags, t_ns)

    def _after_step(self, flags: int, t_ns: int) -> None:
        if flags & K.TOUCHING:
            self._contacts()
            flags = K.buoys_and_dock(self._s, self._c, self._b)
        if flags & K.LEFT_CONTACT:
            self.in_contact = set()
        if flags & K.PASSED_BUOY:
            self.passes.append((self.t_ns or 0, self.next_buoy - 1))
        if flags & K.DOCKED_NOW:
            self._docked_at_ns = t_ns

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
        # read from the state arrays in one go each (``tolist`` gives Python floats)
        x, y, heading, speed, yaw_rate = self._s[K.X : K.YAW + 1].tolist()
        return {
            "boat": {"x": x, "y": y, "heading": heading, "speed": speed, "yaw_rate": yaw_rate},
            "movers": [
                {"name": m.name, "x": row[K.MX], "y": row[K.MY], "radius": row[K.MR]}
                for m, row in zip(self.movers, self._m.tolist(), strict=True)
                if row[K.MMOVING] != 0.0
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
    def _update_clearance(self) -> None:
        """Clearance of the hull to the banks and obstacles; a new contact is a collision,
        after which the boat is pushed back out and stopped (``kernels.clearance``, then
        the contacts here)."""
        flags = K.clearance(self._s, self._c, self._m, self._touch)
        if flags & K.TOUCHING:
            self._contacts()
        elif flags & K.LEFT_CONTACT:
            self.in_contact = set()

    def _contacts(self) -> None:
        """Something touches (``kernels.clearance`` said so): the new contacts are
        collisions, after which the boat is stopped."""
        names = self._touch_names
        touching = {names[i] for i in np.flatnonzero(self._touch)}
        new = touching - self.in_contact
        if new:
            self.collisions += len(new)
            self.contacts.extend((self.t_ns or 0, n) for n in sorted(new))
            self.boat.speed = 0.0
            self.boat.yaw_rate = 0.0
        self.in_contact = touching
        self._c[K.N_CONTACT] = len(touching)
        self.min_clearance = min(self.min_clearance, max(self._s.item(K.CLEAR), 0.0))

    # -- for sensors
    def obstacles_now(self) -> list[Mover]:
        return self.movers
