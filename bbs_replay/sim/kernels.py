"""Compiled kernels (numba) of the canal world's physics step and the sonar's beam geometry.

Why a hand-written fast path: the physics step runs at 100 Hz (about 12,000 times in a
default run) and was, in Python, the largest single cost of a simulated run (about 4.5 µs a
step out of 0.18 s a run). These kernels are ``world.py``'s and ``sensors.py``'s arithmetic
written again, statement for statement, so that a run's floats, and so its log's bytes, do
not change:

- the same IEEE operations in the same order, no ``fastmath`` (no reassociation, no fused
  multiply-adds);
- ``cos``, ``sin``, ``atan2``, ``sqrt``, ``fmod`` from the same libm Python's ``math`` calls
  (numba calls it: ``sqrt`` and ``fmod`` are exact anyway);
- ``math.hypot`` is *not* libm's in CPython (since 3.10 it is its own correctly rounded
  algorithm, ``vector_norm`` in ``mathmodule.c``), so :func:`py_hypot` is that algorithm
  written again (the exact product by Veltkamp-Dekker splitting, which 3.11 uses and which
  gives the same bits as the ``fma`` of 3.12);
- ``x ** 2`` in Python is libm's ``pow(x, 2.0)``, which is not always ``x * x`` (glibc's
  ``pow`` is within 0.52 ULP: about one square in a thousand differs), and LLVM rewrites a
  ``pow(x, 2.0)`` whose exponent it can see into ``x * x``: :func:`py_square` takes the
  exponent from the state array (``s[TWO]``), so libm's ``pow`` is called;
- Python's float ``%`` (numba's follows CPython's: ``fmod``, then the sign rule) and
  ``min``/``max`` (the first argument kept on ties and NaNs) are spelled out.

``tests/test_sim_kernels.py`` checks every kernel against the Python statements it replaces
on random inputs, bit for bit, and the logs of three scenarios x three seeds are unchanged
(``docs/benchmarks.md``). Compiled code is cached on disk (``cache=True``) beside the package.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from bbs_replay.jitcache import ensure_cache_dir

ensure_cache_dir(__file__)  # before the kernels: see bbs_replay/jitcache.py

# -- the state layout: one float64 array for the boat and the world's scalars, one int64
# array for counters and flags (see world.py, which owns them)
X, Y, HEADING, SPEED, YAW, CMD_SPEED, CMD_TURN = range(7)
MAX_SPEED, MAX_TURN, STEER_MIN, STEER_FULL, RADIUS = range(7, 12)
WIDTH, LENGTH, CUR_X, CUR_Y, PATH, MIN_CLEAR, CLEAR = range(12, 19)
PASS_D, DOCK_X, DOCK_Y, DOCK_R, DOCK_V, TWO = range(19, 25)
N_STATE = 25
NEXT_BUOY, SKIPPED, PASSED, N_CONTACT, DOCKED, ANY_MOVING = range(6)
N_COUNTS = 6
# movers: one row each
MX, MY, MR, MVX, MVY, MMOVING = range(6)
# what a step asks the world to do in Python (bits of the returned int)
TOUCHING, LEFT_CONTACT, PASSED_BUOY, DOCKED_NOW = 1, 2, 4, 8

_T27 = 134217729.0  # 2**27 + 1, Veltkamp's splitter


@njit(cache=True, inline="always")
def py_square(x, two):
    """Python's ``x ** 2`` for a float: libm's ``pow(x, 2.0)``, ``two`` a run-time 2.0."""
    return math.pow(x, two)


@njit(cache=True, inline="always")
def py_min(a, b):
    """Python's ``min(a, b)``: ``b`` only when ``b < a``."""
    return b if b < a else a


@njit(cache=True, inline="always")
def py_max(a, b):
    """Python's ``max(a, b)``: ``b`` only when ``b > a``."""
    return b if b > a else a


@njit(cache=True, inline="always")
def py_mod(x, y):
    """Python's float ``x % y``: numba's is CPython's ``float_rem`` (``fmod``, LLVM's
    ``frem``, then the sign rule), checked by the tests."""
    return x % y


@njit(cache=True, inline="always")
def _two_product(x):
    """``x * x`` as an exact double-length (hi, lo), by Veltkamp-Dekker splitting."""
    p = x * x
    t = x * _T27
    hi = t - (t - x)
    lo = x - hi
    e = ((hi * hi - p) + 2.0 * hi * lo) + lo * lo
    return p, e


@njit(cache=True)
def py_hypot(x, y):
    """CPython's ``math.hypot(x, y)`` (``vector_norm`` of ``mathmodule.c``)."""
    ax = abs(x)
    ay = abs(y)
    if math.isinf(ax) or math.isinf(ay):
        return math.inf
    if math.isnan(ax) or math.isnan(ay):
        return math.nan
    mx = ay if ay > ax else ax
    if mx == 0.0:
        return mx
    _, max_e = math.frexp(mx)
    if max_e < -1023:
        # subnormals: CPython scales by DBL_MIN and recurses
        dbl_min = 2.2250738585072014e-308
        return dbl_min * py_hypot(x / dbl_min, y / dbl_min)
    scale = math.ldexp(1.0, -max_e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for i in range(2):
        v = ax if i == 0 else ay
        v *= scale
        phi, plo = _two_product(v)
        s = csum + phi
        slo = (csum - s) + phi
        csum = s
        frac1 += plo
        frac2 += slo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    # dl_mul(-h, h): the exact -h*h
    phi, plo = _two_product(h)
    phi = -phi
    plo = -plo
    s = csum + phi
    slo = (csum - s) + phi
    csum = s
    frac1 += plo
    frac2 += slo
    v = csum - 1.0 + (frac1 + frac2)
    h += v / (2.0 * h)
    return h / scale


@njit(cache=True)
def clearance(s, c, movers, touching):
    """``CanalWorld._update_clearance`` up to the contact bookkeeping: the clearance to the
    banks and obstacles, the hull pushed back out of what it touches. ``touching[0]``,
    ``[1]`` the right and left bank, ``[2 + j]`` mover ``j``. Returns ``TOUCHING`` when
    something touches (the world then does the rest in Python), else updates
    ``min_clearance`` and returns ``LEFT_CONTACT`` if contacts were held before, or 0."""
    r = s[RADIUS]
    by = s[Y]
    width = s[WIDTH]
    a = by - r
    cc = width - by - r
    clear = cc if cc < a else a
    touched = False
    touching[:] = False
    if by - r < 0.0:
        touching[0] = True
        touched = True
        s[Y] = r
    elif by + r > width:
        touching[1] = True
        touched = True
        s[Y] = width - r
    for j in range(movers.shape[0]):
        bx = s[X]
        by = s[Y]
        mx = movers[j, MX]
        my = movers[j, MY]
        mr = movers[j, MR]
        dx = bx - mx
        dy = by - my
        reach = r + mr + 1.0
        if (dx > reach or -dx > reach) and (dx > clear + reach or -dx > clear + reach):
            continue
        d = py_hypot(dx, dy)
        cj = d - r - mr
        if cj < clear:
            clear = cj
        if cj < 0.0:
            touching[2 + j] = True
            touched = True
            push = (r + mr) / d if d > 0 else 1.0
            s[X] = mx + dx * push
            s[Y] = my + dy * push
    s[CLEAR] = clear
    if touched:
        return TOUCHING
    out = 0
    if c[N_CONTACT] > 0:
        c[N_CONTACT] = 0
        out = LEFT_CONTACT
    if clear < 0.0:
        clear = 0.0
    if clear < s[MIN_CLEAR]:
        s[MIN_CLEAR] = clear
    return out


@njit(cache=True)
def buoys_and_dock(s, c, buoys):
    """``CanalWorld._update_buoys`` and ``_update_dock``: ``PASSED_BUOY`` when buoy
    ``c[NEXT_BUOY] - 1`` was just passed, ``DOCKED_NOW`` when the boat just docked."""
    out = 0
    bx = s[X]
    by = s[Y]
    pd = s[PASS_D]
    d2 = pd * pd
    reach = pd + 1.0
    nxt = c[NEXT_BUOY]
    two = s[TWO]
    for j in range(nxt, buoys.shape[0]):
        x = buoys[j, 0]
        y = buoys[j, 1]
        if bx - x > reach or x - bx > reach:
            continue
        if py_square(bx - x, two) + py_square(by - y, two) <= d2:
            c[SKIPPED] += j - nxt
            c[PASSED] += 1
            c[NEXT_BUOY] = j + 1
            out |= PASSED_BUOY
            break
    if c[DOCKED] == 0 and (
        py_hypot(s[X] - s[DOCK_X], s[Y] - s[DOCK_Y]) <= s[DOCK_R] and s[SPEED] <= s[DOCK_V]
    ):
        c[DOCKED] = 1
        out |= DOCKED_NOW
    return out


@njit(cache=True)
def physics_step(s, c, movers, buoys, touching, dt, a_speed, a_turn):
    """One ``CanalWorld.step`` of ``dt`` s (``a_*``: the lags' gains): the boat's dynamics
    (``Boat.integrate``), its motion with the current, the movers, then the clearance;
    when nothing touches also the buoys and the dock. Returns the bits of what is left to
    Python (``TOUCHING``: the contacts, then :func:`buoys_and_dock`)."""
    # Boat.integrate
    cmd_u = py_min(py_max(s[CMD_SPEED], 0.0), s[MAX_SPEED])
    mt = s[MAX_TURN]
    u = s[SPEED]
    if u <= s[STEER_MIN]:
        steer = 0.0
    elif u >= s[STEER_FULL]:
        steer = 1.0
    else:
        steer = (u - s[STEER_MIN]) / (s[STEER_FULL] - s[STEER_MIN])
    cmd_r = py_min(py_max(s[CMD_TURN], -mt), mt) * steer
    s[SPEED] += a_speed * (cmd_u - s[SPEED])
    s[YAW] += a_turn * (cmd_r - s[YAW])
    s[HEADING] = py_mod(s[HEADING] + s[YAW] * dt + math.pi, 2 * math.pi) - math.pi
    # the motion
    speed = s[SPEED]
    heading = s[HEADING]
    dx = (speed * math.cos(heading) + s[CUR_X]) * dt
    dy = (speed * math.sin(heading) + s[CUR_Y]) * dt
    s[X] += dx
    s[Y] += dy
    s[PATH] += py_hypot(dx, dy)
    if c[ANY_MOVING]:
        width = s[WIDTH]
        length = s[LENGTH]
        for j in range(movers.shape[0]):
            if movers[j, MMOVING] == 0.0:
                continue
            movers[j, MX] += movers[j, MVX] * dt
            movers[j, MY] += movers[j, MVY] * dt
            r = movers[j, MR]
            my = movers[j, MY]
            if my < r or my > width - r:
                movers[j, MVY] = -movers[j, MVY]
                movers[j, MY] = py_min(py_max(my, r), width - r)
            mx = movers[j, MX]
            if mx < r or mx > length - r:
                movers[j, MVX] = -movers[j, MVX]
                movers[j, MX] = py_min(py_max(mx, r), length - r)
    out = clearance(s, c, movers, touching)
    if out & TOUCHING:
        return out
    return out | buoys_and_dock(s, c, buoys)


def new_state() -> tuple[np.ndarray, np.ndarray]:
    """A zeroed state and counts (``s[TWO]`` set)."""
    s = np.zeros(N_STATE, dtype=np.float64)
    s[TWO] = 2.0
    return s, np.zeros(N_COUNTS, dtype=np.int64)


# -- Python's random.Random (MT19937), compiled, so that a compiled sensor draws its noise from
# the same stream: ``mt`` holds the 624 words and the position (CPython's ``getstate()``), and
# ``aux[0]`` the cached second Gaussian of ``Random.gauss`` (NaN: none; a drawn value is never
# NaN). The world hands a stream over between Python and the kernels (``CanalWorld.rng``).
_MT_N, _MT_M = 624, 397


def rng_to_arrays(state: tuple) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
    """``random.Random.getstate()`` as the kernels' arrays."""
    version, words, gauss_next = state
    assert version == 3 and len(words) == _MT_N + 1
    mt = np.array(words, dtype=np.int64)
    aux = np.array([math.nan if gauss_next is None else gauss_next], dtype=np.float64)
    return mt, aux


def rng_from_arrays(mt: np.ndarray, aux: np.ndarray) -> tuple:  # type: ignore[type-arg]
    """The kernels' arrays as a ``random.Random.setstate()`` argument."""
    g = aux.item(0)
    return (3, tuple(int(w) for w in mt), None if g != g else g)


@njit(cache=True)
def _genrand(mt):
    """CPython's ``genrand_uint32``."""
    i = mt[_MT_N]
    if i >= _MT_N:
        for kk in range(_MT_N):
            y = (mt[kk] & 0x80000000) | (mt[(kk + 1) % _MT_N] & 0x7FFFFFFF)
            v = mt[(kk + _MT_M) % _MT_N] ^ (y >> 1)
            if y & 1:
                v ^= 0x9908B0DF
            mt[kk] = v
        i = 0
    y = mt[i]
    mt[_MT_N] = i + 1
    y ^= y >> 11
    y ^= (y << 7) & 0x9D2C5680
    y ^= (y << 15) & 0xEFC60000
    y ^= y >> 18
    return y & 0xFFFFFFFF


@njit(cache=True)
def py_random(mt):
    """``random.Random.random()``: 53 bits from two words."""
    a = _genrand(mt) >> 5
    b = _genrand(mt) >> 6
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def py_gauss(mt, aux, mu, sigma):
    """``random.Random.gauss(mu, sigma)`` (random.py's, with its cached second value)."""
    z = aux[0]
    aux[0] = math.nan
    if z != z:
        x2pi = py_random(mt) * (2.0 * math.pi)
        g2rad = math.sqrt(-2.0 * math.log(1.0 - py_random(mt)))
        z = math.cos(x2pi) * g2rad
        aux[0] = math.sin(x2pi) * g2rad
    return mu + z * sigma


@njit(cache=True)
def sonar(s, movers, angles, max_r, noise, dropout, mt, aux, out):
    """``Sonar.sample``'s ranges into ``out``: each beam to the nearest bank or obstacle,
    obstacles beyond the range by a metre left out, then dropout or Gaussian noise drawn
    from the sensor's stream."""
    bx = s[X]
    by = s[Y]
    heading = s[HEADING]
    width = s[WIDTH]
    reach = max_r + 1.0
    far = py_square(reach, s[TWO])
    n = movers.shape[0]
    obs = np.empty((n, 5), dtype=np.float64)
    k = 0
    for j in range(n):
        ox = movers[j, MX] - bx
        oy = movers[j, MY] - by
        rad = movers[j, MR]
        d2 = ox * ox + oy * oy
        if d2 > far and math.sqrt(d2) - rad > reach:
            continue
        obs[k, 0] = ox
        obs[k, 1] = oy
        obs[k, 2] = rad
        obs[k, 3] = d2
        obs[k, 4] = rad * rad
        k += 1
    for i in range(angles.shape[0]):
        h = heading + angles[i]
        ux = math.cos(h)
        uy = math.sin(h)
        r = max_r
        if uy < -1e-9:
            r = py_min(r, -by / uy)
        elif uy > 1e-9:
            r = py_min(r, (width - by) / uy)
        for q in range(k):
            rad = obs[q, 2]
            along = obs[q, 0] * ux + obs[q, 1] * uy
            if along <= 0.0 or along - rad >= r:
                continue
            perp2 = obs[q, 3] - along * along
            rad2 = obs[q, 4]
            if perp2 < rad2:
                r = py_min(r, along - math.sqrt(rad2 - perp2))
        if py_random(mt) < dropout:
            r = max_r
        elif r < max_r:
            r = py_min(max_r, py_max(0.0, r + py_gauss(mt, aux, 0.0, noise)))
        out[i] = r


@njit(cache=True, inline="always")
def _wrap(a):
    """``sensors._wrap``: an angle into [-pi, pi)."""
    return py_mod(a + math.pi, 2 * math.pi) - math.pi


@njit(cache=True)
def position(s, xy_sd, heading_sd, speed_sd, mt, aux):
    """``Position.sample``'s fields (x, y, heading, speed), noise drawn in that order."""
    x = s[X] + py_gauss(mt, aux, 0.0, xy_sd)
    y = s[Y] + py_gauss(mt, aux, 0.0, xy_sd)
    heading = _wrap(s[HEADING] + py_gauss(mt, aux, 0.0, heading_sd))
    speed = py_max(0.0, s[SPEED] + py_gauss(mt, aux, 0.0, speed_sd))
    return x, y, heading, speed


@njit(cache=True)
def camera(s, targets, half_fov, p_detect, range_sd, bearing_sd, mt, aux, out, which):
    """``Camera.sample``'s blobs: ``targets`` rows (x, y, radius, max range); blob ``k``'s
    bearing, range and size in ``out[0..2, k]``, its target's row in ``which[k]``. Returns
    the number of blobs."""
    bx = s[X]
    by = s[Y]
    heading = s[HEADING]
    k = 0
    for j in range(targets.shape[0]):
        max_range = targets[j, 3]
        dx = targets[j, 0] - bx
        dy = targets[j, 1] - by
        rng_m = py_hypot(dx, dy)
        if rng_m > max_range or rng_m < 0.3:
            continue
        bearing = _wrap(math.atan2(dy, dx) - heading)
        if abs(bearing) > half_fov:
            continue
        if py_random(mt) > p_detect * (1.0 - 0.5 * rng_m / max_range):
            continue
        measured = py_max(0.1, rng_m * (1.0 + py_gauss(mt, aux, 0.0, range_sd)))
        out[0, k] = _wrap(bearing + py_gauss(mt, aux, 0.0, bearing_sd))
        out[1, k] = measured
        out[2, k] = 2.0 * math.atan2(targets[j, 2], measured)
        which[k] = j
        k += 1
    return k


@njit(cache=True)
def sonar_threat(angles, ranges, weights, safe, thirty_deg):
    """``AvoidObstacle.step``'s pass over the beams: the weighted clearance, the nearest
    echo ahead, and per side the threat and the free room (``clear, front, push_left,
    push_right, free_left, free_right``)."""
    clear = safe
    front = safe
    push_left = 0.0
    push_right = 0.0
    free_left = 0.0
    free_right = 0.0
    for i in range(angles.shape[0]):
        a = angles[i]
        r = ranges[i]
        weight = weights[i]
        closeness = py_max(0.0, (safe - r) / safe) * weight
        clear = py_min(clear, safe - (safe - r) * weight if r < safe else r)
        if abs(a) <= thirty_deg:
            front = py_min(front, r)
        if a > 1e-9:
            push_left += closeness
            free_left += py_min(r, safe * 2)
        elif a < -1e-9:
            push_right += closeness
            free_right += py_min(r, safe * 2)
    return clear, front, push_left, push_right, free_left, free_right
