"""The boat's sensors: a camera blob finder, a position sensor and a sonar fan.

Each reads the world's ground truth at its own rate and adds seeded noise from
``world.rng(name)`` (seeded by the run seed and the sensor's name only). Angles are radians,
bearings relative to the bow, positive to port (left).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from ..components import FieldType, Sensor
from ..timeutil import hz, millis
from . import kernels as K  # noqa: N812 - the layout's names, short
from .scenario import DOCK_COLOR, CameraSpec, PositionSpec, SonarSpec
from .world import CanalWorld

_TWO_PI = 2 * math.pi


def _wrap(a: float) -> float:
    return (a + math.pi) % _TWO_PI - math.pi


class _SimSensor(Sensor):
    """A sensor of the canal world, scheduled by its scenario section (rate, phase, jitter)."""

    def __init__(self, name: str, world: CanalWorld, spec: CameraSpec | PositionSpec | SonarSpec):
        super().__init__(
            name, hz(spec.rate_hz), phase_ns=millis(spec.phase_ms), jitter_ns=millis(spec.jitter_ms)
        )
        self.world = world


class Camera(_SimSensor):
    """Blob finder: buoys (within ``range_m``) and the dock (within ``dock_range_m``) inside
    the field of view. Per blob: ``bearing`` (rad), ``range`` (m), ``size`` (apparent angular
    size, rad) and ``color``; each is detected with probability ``p_detect`` falling to half
    of it at the edge of range, and carries Gaussian bearing and proportional range noise."""

    fields: ClassVar[Mapping[str, FieldType]] = {
        "count": "int64",
        "bearing": "repeated double",
        "range": "repeated double",
        "size": "repeated double",
        "color": "repeated string",
    }

    def __init__(self, name: str, world: CanalWorld, spec: CameraSpec) -> None:
        super().__init__(name, world, spec)
        self.half_fov = math.radians(spec.fov_deg) / 2
        self.spec = spec
        self.bearing_sd = math.radians(spec.bearing_noise_deg)
        d = world.dock
        dock_size = max(world.dock.radius * 0.5, 1.0)
        self.targets = [(x, y, c, r, spec.range_m) for x, y, c, r in world.buoys]
        self.targets.append((d.x, d.y, DOCK_COLOR, dock_size, spec.dock_range_m))
        self._target_array = np.array([(x, y, r, m) for x, y, _, r, m in self.targets],
                                      dtype=np.float64).reshape(-1, 4)  # fmt: skip
        self._colors = [c for _, _, c, _, _ in self.targets]
        self._out = np.empty((3, len(self.targets)), dtype=np.float64)
        self._which = np.empty(len(self.targets), dtype=np.int64)

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        # compiled (``kernels.camera``: the statements of ``sample_python``, the same stream)
        w = self.world
        mt, aux = w.compiled_rng(self.name)
        spec = self.spec
        out, which = self._out, self._which
        k = K.camera(w.state_array, self._target_array, self.half_fov, spec.p_detect,
                     spec.range_noise_frac, self.bearing_sd, mt, aux, out, which)  # fmt: skip
        colors = self._colors
        return {
            "count": k,
            "bearing": out[0, :k].tolist(),
            "range": out[1, :k].tolist(),
            "size": out[2, :k].tolist(),
            "color": [colors[j] for j in which[:k].tolist()],
        }

    def sample_python(self, t_ns: int) -> Mapping[str, Any]:
        """:meth:`sample` in plain Python: the specification of the kernel (tests)."""
        w = self.world
        b = w.boat
        rng = w.rng(self.name)
        gauss, rand = rng.gauss, rng.random
        spec = self.spec
        bearings: list[float] = []
        ranges: list[float] = []
        sizes: list[float] = []
        colors: list[str] = []
        for x, y, color, radius, max_range in self.targets:
            dx, dy = x - b.x, y - b.y
            rng_m = math.hypot(dx, dy)
            if rng_m > max_range or rng_m < 0.3:
                continue
            bearing = _wrap(math.atan2(dy, dx) - b.heading)
            if abs(bearing) > self.half_fov:
                continue
            if rand() > spec.p_detect * (1.0 - 0.5 * rng_m / max_range):
                continue
            measured = max(0.1, rng_m * (1.0 + gauss(0.0, spec.range_noise_frac)))
            bearings.append(_wrap(bearing + gauss(0.0, self.bearing_sd)))
            ranges.append(measured)
            sizes.append(2.0 * math.atan2(radius, measured))
            colors.append(color)
        return {
            "count": len(colors),
            "bearing": bearings,
            "range": ranges,
            "size": sizes,
            "color": colors,
        }


class Position(_SimSensor):
    """Position fix: ``x``, ``y`` (m), ``heading`` (rad), ``speed`` (m/s through the water),
    each with Gaussian noise."""

    fields: ClassVar[Mapping[str, FieldType]] = {
        "x": "double",
        "y": "double",
        "heading": "double",
        "speed": "double",
    }

    def __init__(self, name: str, world: CanalWorld, spec: PositionSpec) -> None:
        super().__init__(name, world, spec)
        self.spec = spec
        self.heading_sd = math.radians(spec.heading_noise_deg)

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        # compiled (``kernels.position``: the statements of ``sample_python``, the same stream)
        w = self.world
        mt, aux = w.compiled_rng(self.name)
        s = self.spec
        x, y, heading, speed = K.position(w.state_array, s.xy_noise_m, self.heading_sd,
                                          s.speed_noise_mps, mt, aux)  # fmt: skip
        return {"x": x, "y": y, "heading": heading, "speed": speed}

    def sample_python(self, t_ns: int) -> Mapping[str, Any]:
        """:meth:`sample` in plain Python: the specification of the kernel (tests)."""
        w = self.world
        b = w.boat
        gauss = w.rng(self.name).gauss
        s = self.spec
        return {
            "x": b.x + gauss(0.0, s.xy_noise_m),
            "y": b.y + gauss(0.0, s.xy_noise_m),
            "heading": _wrap(b.heading + gauss(0.0, self.heading_sd)),
            "speed": max(0.0, b.speed + gauss(0.0, s.speed_noise_mps)),
        }


class Sonar(_SimSensor):
    """A fan of ``beams`` beams spread evenly over ``fan_deg`` around the bow; each gives the
    range (m) to the nearest bank or obstacle along it, ``range_m`` if nothing is nearer.
    Gaussian range noise; a beam drops out (reads ``range_m``) with probability
    ``dropout``. Buoys are too small to return an echo."""

    fields: ClassVar[Mapping[str, FieldType]] = {
        "angles": "repeated double",
        "ranges": "repeated double",
    }

    def __init__(self, name: str, world: CanalWorld, spec: SonarSpec) -> None:
        super().__init__(name, world, spec)
        self.spec = spec
        half = math.radians(spec.fan_deg) / 2
        n = spec.beams
        self.angles = [-half + 2 * half * i / (n - 1) for i in range(n)]
        self._angle_array = np.array(self.angles, dtype=np.float64)
        self._ranges = np.empty(n, dtype=np.float64)

    def sample(self, t_ns: int) -> Mapping[str, Any]:
        # compiled (``kernels.sonar``, the statements of ``sample_python`` and the same
        # stream of noise): 19 beams with a Gaussian each were a tenth of a run in Python
        w = self.world
        mt, aux = w.compiled_rng(self.name)
        spec = self.spec
        out = self._ranges
        K.sonar(w.state_array, w.mover_table, self._angle_array, spec.range_m, spec.noise_m,
                spec.dropout, mt, aux, out)  # fmt: skip
        return {"angles": list(self.angles), "ranges": out.tolist()}

    def sample_python(self, t_ns: int) -> Mapping[str, Any]:
        """:meth:`sample` in plain Python: the specification of the kernel (tests)."""
        w = self.world
        b = w.boat
        rng = w.rng(self.name)
        gauss, rand = rng.gauss, rng.random
        max_r = self.spec.range_m
        noise = self.spec.noise_m
        dropout = self.spec.dropout
        width = w.width
        # per obstacle, what every beam uses: its offset, its squared distance and radius
        # (hoisted out of the beam loop; each is the same float the loop computed)
        bx, by, heading = b.x, b.y, b.heading
        # An obstacle whose nearest point is beyond the fan's range by a metre cannot shorten
        # a beam (a hit would be at least that far, and a metre is far above rounding), so it
        # is left out of the beam loop: the same ranges, for fewer iterations.
        far = (max_r + 1.0) ** 2
        obstacles = []
        for m in w.movers:
            ox, oy, rad = m.x - bx, m.y - by, m.radius
            d2 = ox * ox + oy * oy
            if d2 > far and math.sqrt(d2) - rad > max_r + 1.0:
                continue
            obstacles.append((ox, oy, rad, d2, rad * rad))
        cos, sin, sqrt = math.cos, math.sin, math.sqrt
        ranges: list[float] = []
        for a in self.angles:
            h = heading + a
            ux, uy = cos(h), sin(h)
            r = max_r
            if uy < -1e-9:
                r = min(r, -by / uy)
            elif uy > 1e-9:
                r = min(r, (width - by) / uy)
            for ox, oy, rad, d2, rad2 in obstacles:
                along = ox * ux + oy * uy
                if along <= 0.0 or along - rad >= r:
                    continue
                perp2 = d2 - along * along
                if perp2 < rad2:
                    r = min(r, along - sqrt(rad2 - perp2))
            if rand() < dropout:
                r = max_r
            elif r < max_r:
                r = min(max_r, max(0.0, r + gauss(0.0, noise)))
            ranges.append(r)
        return {"angles": list(self.angles), "ranges": ranges}
