"""The boat's behaviors. Each reads only its sensors' latest readings (plus, for
``keep_in_canal``, the canal's width from the chart) and votes on ``speed`` (m/s) and
``turn_rate`` (rad/s, positive to port). Rates, lifetimes and priority rules are in
``docs/simulation.md``; every number comes from the scenario's ``[behaviors.*]`` tables.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from ..components import Behavior
from ..records import Reading
from ..timeutil import hz, millis, seconds
from ..vote import Ballot
from . import kernels as K  # noqa: N812 - the layout's names, short
from .scenario import (
    BUOY_COLORS,
    DOCK_COLOR,
    AvoidSpec,
    CruiseSpec,
    DockBehaviorSpec,
    KeepInCanalSpec,
    TrackBuoySpec,
    WanderSpec,
)

SPEED = "speed"
TURN = "turn_rate"
_THIRTY_DEG = math.radians(30)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _clamp(x: float, lim: float) -> float:
    return min(max(x, -lim), lim)


class _SimBehavior(Behavior):
    """Common set-up: schedule and lifetime from the spec, the turn-rate limit."""

    def __init__(self, name: str, spec: Any, sensors: Iterable[str], max_turn: float) -> None:
        super().__init__(
            name,
            hz(spec.rate_hz),
            phase_ns=millis(spec.phase_ms),
            latency_ns=millis(spec.latency_ms),
            sensors=sensors,
            enabled=spec.enabled,
        )
        self.lifetime_ns = seconds(spec.lifetime_s)
        self.max_turn = max_turn


def _data(readings: Mapping[str, Reading | None], name: str) -> Mapping[str, Any] | None:
    r = readings.get(name)
    return None if r is None else r.data


class Cruise(_SimBehavior):
    """Votes the cruising speed, always, at a low fixed priority."""

    def __init__(self, name: str, spec: CruiseSpec, max_turn: float) -> None:
        super().__init__(name, spec, (), max_turn)
        self.spec = spec

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot]:
        s = self.spec
        return [Ballot(SPEED, s.speed_mps, s.priority, self.lifetime_ns)]


class Wander(_SimBehavior):
    """Priority 0: a slow random walk of the turn rate and a gentle speed, which count only
    when no other behavior votes on the effector (the seed's wandering)."""

    def __init__(
        self, name: str, spec: WanderSpec, max_turn: float, rng: Callable[[str], random.Random]
    ) -> None:
        super().__init__(name, spec, (), max_turn)
        self.spec = spec
        self.rng = rng
        self.turn = 0.0

    def setup(self) -> None:
        self.turn = 0.0

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot]:
        lim = math.radians(self.spec.turn_dps)
        self.turn = _clamp(0.7 * self.turn + self.rng(self.name).gauss(0.0, 0.6 * lim), lim)
        return [
            Ballot(TURN, self.turn, 0.0, self.lifetime_ns),
            Ballot(SPEED, self.spec.speed_mps, 0.0, self.lifetime_ns),
        ]


class TrackBuoy(_SimBehavior):
    """Steers for the next buoy: the nearest buoy blob within ``acquire_m`` not yet reached
    (farther ones may not be the next), followed as a point
    in the world (camera bearing and range placed with the position fix), kept for
    ``memory_s`` when the camera loses it. It aims ``side_offset_m`` beside the buoy (red
    kept to starboard, green to port) and counts it reached within ``reached_m`` or once it
    is abeam and behind. Turn vote: ``gain`` x bearing error at fixed ``priority``."""

    def __init__(self, name: str, spec: TrackBuoySpec, max_turn: float) -> None:
        super().__init__(name, spec, ("camera", "position"), max_turn)
        self.spec = spec
        self.target: tuple[float, float, str] | None = None
        self.seen_ns = 0
        self.done: list[tuple[float, float]] = []

    def setup(self) -> None:
        self.target = None
        self.seen_ns = 0
        self.done = []

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot] | None:
        pos = _data(readings, "position")
        if pos is None:
            return None
        x, y, h = pos["x"], pos["y"], pos["heading"]
        s = self.spec
        cam = _data(readings, "camera")
        if cam is not None:
            self._update(t_ns, cam, x, y, h)
        if self.target is not None and t_ns - self.seen_ns > seconds(s.memory_s):
            self.target = None
        if self.target is None:
            return None
        tx, ty, color = self.target
        dx, dy = tx - x, ty - y
        dist = math.hypot(dx, dy)
        rel = _wrap(math.atan2(dy, dx) - h)
        if dist < s.reached_m or (dist < 2 * s.reached_m and abs(rel) > math.radians(100)):
            self.done.append((tx, ty))
            self.target = None
            return None
        # aim beside the buoy: red kept to starboard (aim to its port side), green to port
        side = 1.0 if color == "red" else -1.0
        off = min(s.side_offset_m, 0.5 * dist)
        ax, ay = tx - side * off * dy / dist, ty + side * off * dx / dist
        err = _wrap(math.atan2(ay - y, ax - x) - h)
        return [Ballot(TURN, _clamp(s.gain * err, self.max_turn), s.priority, self.lifetime_ns)]

    def _update(self, t_ns: int, cam: Mapping[str, Any], x: float, y: float, h: float) -> None:
        best: tuple[float, float, float, str] | None = None
        for b, r, c in zip(cam["bearing"], cam["range"], cam["color"], strict=True):
            if c not in BUOY_COLORS:
                continue
            bx, by = x + r * math.cos(h + b), y + r * math.sin(h + b)
            if any((bx - px) ** 2 + (by - py) ** 2 < 25.0 for px, py in self.done):
                continue
            if self.target is not None:
                # keep following the same buoy: the blob nearest the current estimate
                key = (bx - self.target[0]) ** 2 + (by - self.target[1]) ** 2
                if key > 36.0:
                    continue
            elif r > self.spec.acquire_m:
                continue  # too far to be sure it is the next one: look on
            else:
                key = r
            if best is None or key < best[0]:
                best = (key, bx, by, c)
        if best is None:
            return
        _, bx, by, c = best
        if self.target is not None:
            tx, ty, _ = self.target
            bx, by = 0.5 * (tx + bx), 0.5 * (ty + by)
        self.target = (bx, by, c)
        self.seen_ns = t_ns


class AvoidObstacle(_SimBehavior):
    """Turns away from what the sonar sees, and slows down.

    Clearance ``c``: the smallest beam range, a beam's closeness weighted from 1 dead ahead
    down to ``side_weight`` abeam. ``c >= safe_m``: no vote. Below: priority rising
    quadratically from ``priority_low`` to ``priority_high`` as ``c`` falls to ``imminent_m``;
    ``p_max`` (an override) when an echo within 30 degrees of the bow is nearer than
    ``imminent_m``, or ``c < 0.6 imminent_m``. The turn goes away from the side whose near
    echoes weigh more (an echo dead ahead only: the freer side, kept while balanced), from
    30% of the maximum turn rate up to all of it as the threat grows. The speed vote falls
    from the cruise speed to ``min_speed_mps`` (never so slow that the boat loses steerage).
    """

    def __init__(
        self, name: str, spec: AvoidSpec, max_turn: float, p_max: float, cruise_mps: float
    ) -> None:
        super().__init__(name, spec, ("sonar",), max_turn)
        self.spec = spec
        self.p_max = p_max
        self.cruise = cruise_mps
        self.side = 0.0
        self._angles: list[float] = []
        self._weights: list[float] = []
        self._arrays = (np.empty(0), np.empty(0))

    def setup(self) -> None:
        self.side = 0.0

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot] | None:
        sonar = _data(readings, "sonar")
        if sonar is None:
            return None
        s = self.spec
        safe, imminent = s.safe_m, s.imminent_m
        angles, ranges = sonar["angles"], sonar["ranges"]
        if angles != self._angles:  # the beams' weights, computed once per fan
            self._angles = list(angles)
            self._weights = [
                s.side_weight + (1.0 - s.side_weight) * max(math.cos(a), 0.0) for a in angles
            ]
            self._arrays = (np.array(angles, dtype=np.float64),
                            np.array(self._weights, dtype=np.float64))  # fmt: skip
        if len(ranges) != len(angles):
            raise ValueError("sonar reading: as many ranges as angles expected")
        # the pass over the beams, compiled (the same statements; see ``threat_python``)
        clear, front, push_left, push_right, free_left, free_right = K.sonar_threat(
            self._arrays[0], np.array(ranges, dtype=np.float64), self._arrays[1], safe,
            _THIRTY_DEG,
        )  # fmt: skip
        if clear >= safe:
            self.side = 0.0
            return None
        # turn away from the more threatening side; an echo dead ahead only: the freer side
        if push_left > 1.2 * push_right + 0.05:
            want = -1.0
        elif push_right > 1.2 * push_left + 0.05:
            want = 1.0
        else:
            want = self.side or (1.0 if free_left >= free_right else -1.0)
        self.side = want
        threat = min(1.0, (safe - clear) / (safe - imminent))
        if front < imminent or clear < imminent * 0.6:
            prio = self.p_max
        else:
            prio = s.priority_low + (s.priority_high - s.priority_low) * threat * threat
        turn = self.side * self.max_turn * min(1.0, 0.3 + threat)
        speed = s.min_speed_mps + (self.cruise - s.min_speed_mps) * (1.0 - threat)
        return [
            Ballot(TURN, turn, prio, self.lifetime_ns),
            Ballot(SPEED, max(speed, s.min_speed_mps), prio, self.lifetime_ns),
        ]


    def threat_python(
        self, angles: list[float], ranges: list[float], weights: list[float]
    ) -> tuple[float, float, float, float, float, float]:
        """``kernels.sonar_threat`` in plain Python: its specification (tests)."""
        s = self.spec
        safe = s.safe_m
        clear = safe
        front = safe
        push_left = push_right = 0.0  # how much the near echoes on each side threaten
        free_left = free_right = 0.0
        for a, r, weight in zip(angles, ranges, weights, strict=True):
            # a beam matters as if nearer the more it points ahead (weight)
            closeness = max(0.0, (safe - r) / safe) * weight
            clear = min(clear, safe - (safe - r) * weight if r < safe else r)
            if abs(a) <= _THIRTY_DEG:
                front = min(front, r)
            if a > 1e-9:
                push_left += closeness
                free_left += min(r, safe * 2)
            elif a < -1e-9:
                push_right += closeness
                free_right += min(r, safe * 2)
        return clear, front, push_left, push_right, free_left, free_right


class Dock(_SimBehavior):
    """Takes over near the dock: once the dock blob is within ``engage_m`` and no buoy is seen
    nearer, steers into it (``gain`` x bearing) and slows to ``approach_gain`` x (range -
    ``stop_m``), at ``priority``; within ``final_m`` the speed vote has ``p_max`` (an
    override) so the boat stops in the berth. Remembers the dock for ``memory_s``."""

    def __init__(
        self, name: str, spec: DockBehaviorSpec, max_turn: float, p_max: float, cruise_mps: float
    ) -> None:
        super().__init__(name, spec, ("camera", "position"), max_turn)
        self.spec = spec
        self.p_max = p_max
        self.cruise = cruise_mps
        self.dock: tuple[float, float] | None = None
        self.seen_ns = 0

    def setup(self) -> None:
        self.dock = None
        self.seen_ns = 0

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot] | None:
        pos = _data(readings, "position")
        cam = _data(readings, "camera")
        if pos is None:
            return None
        x, y, h = pos["x"], pos["y"], pos["heading"]
        s = self.spec
        if cam is not None:
            dock_r: float | None = None
            buoy_r = math.inf
            for b, r, c in zip(cam["bearing"], cam["range"], cam["color"], strict=True):
                if c == DOCK_COLOR:
                    dock_r = r
                    self.dock = (x + r * math.cos(h + b), y + r * math.sin(h + b))
                    self.seen_ns = t_ns
                else:
                    buoy_r = min(buoy_r, r)
            if dock_r is not None and buoy_r < dock_r:
                self.dock = None  # buoys still to pass first
        if self.dock is None or t_ns - self.seen_ns > seconds(s.memory_s):
            return None
        dx, dy = self.dock[0] - x, self.dock[1] - y
        dist = math.hypot(dx, dy)
        if dist > s.engage_m:
            return None
        err = _wrap(math.atan2(dy, dx) - h)
        speed = min(self.cruise, s.approach_gain * max(0.0, dist - s.stop_m))
        if abs(err) > math.radians(90):
            speed = 0.0  # overshot: stop rather than drive away
        speed_prio = self.p_max if dist < s.final_m else s.priority
        return [
            Ballot(TURN, _clamp(s.gain * err, self.max_turn), s.priority, self.lifetime_ns),
            Ballot(SPEED, speed, speed_prio, self.lifetime_ns),
        ]


class KeepInCanal(_SimBehavior):
    """Chart-based bank keeping: from the position fix, the distance to the nearer bank
    predicted ``lookahead_s`` ahead. Inside ``margin_m``: steers to a heading along the canal
    angled away from that bank (up to 45 degrees), with priority rising quadratically from 0
    to ``priority_high`` at the bank."""

    def __init__(
        self, name: str, spec: KeepInCanalSpec, max_turn: float, width_m: float, hull_m: float
    ) -> None:
        super().__init__(name, spec, ("position",), max_turn)
        self.spec = spec
        self.width = width_m
        self.hull = hull_m

    def step(self, t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot] | None:
        pos = _data(readings, "position")
        if pos is None:
            return None
        s = self.spec
        y, h, u = pos["y"], pos["heading"], pos["speed"]
        y_ahead = y + u * math.sin(h) * s.lookahead_s
        d_right = min(y, y_ahead) - self.hull
        d_left = self.width - max(y, y_ahead) - self.hull
        d = min(d_left, d_right)
        if d >= s.margin_m:
            return None
        closeness = min(1.0, max(0.0, 1.0 - d / s.margin_m))
        away = 1.0 if d_right < d_left else -1.0  # +y is away from the right bank
        along = 0.0 if math.cos(h) >= 0.0 else math.pi
        # along the canal, angled away from the bank
        desired = _wrap(
            along + away * (1.0 if along == 0.0 else -1.0) * math.radians(45) * closeness
        )
        err = _wrap(desired - h)
        prio = s.priority_high * closeness * closeness
        if prio <= 0.0:
            return None
        return [Ballot(TURN, _clamp(s.gain * err, self.max_turn), prio, self.lifetime_ns)]
