"""Wind: a constant force from a heading, wind given as air speed, and seeded Dryden-type turbulence.

Conventions (as ArduPilot's SIM_WIND_DIR): a wind "from heading h" (rad, clockwise from north) blows
towards h + pi, so its force and its air velocity point along -(cos h, sin h, 0) in NED.

Turbulence ("Dryden-type"): each NED axis is a first-order Gauss-Markov process, the shaping filter of
the Dryden longitudinal spectrum  Phi(w) = sigma^2 (2L / (pi V)) / (1 + (L w / V)^2), discretised exactly at the
physics step:  g[k+1] = a g[k] + sqrt(1 - a^2) n[k],  a = exp(-dt / tau),  tau = L / V,  n ~ N(0, 1).
Correlation times: GUST_TIME_CONSTANT_S, 2 s horizontal and 1 s vertical — a choice for gusts that a
position controller has to fight, shorter than MIL-F-8785C's low-altitude scale lengths would give (at 10 m:
L_w ~ 10 m, L_u ~ 67 m: 2 s vertical, 13 s horizontal at 5 m/s); the vertical rms is GUST_VERTICAL_RATIO (0.5) of the
horizontal (the standard's sigma_w / sigma_u near 10 m). The rms (``intensity``) is a force
in N, or a speed in m/s when the wind is given as speed (then the drag model makes the force).

Random numbers come from a counter-based generator inside the compiled code (SplitMix64 of
key + counter, Box-Muller), keyed per vehicle by ``vehicle_key(seed, i)`` (numpy SeedSequence), so vehicle i's
gusts depend only on (seed, i) and the number of steps taken: the same in a batch of 1 or of 1024, bit for bit.

Every wind model here has the same one method, ``update(t_s, position_ned_m) -> WindSample``; the compiled
simulator calls the same functions (``gust_step``, ``wind_sample``) on its own arrays.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

GUST_TIME_CONSTANT_S = (2.0, 2.0, 1.0)  # north, east, down correlation times
GUST_VERTICAL_RATIO = 0.5

# per-vehicle wind row
W_FORCE = 0  # (3) mean force, N, NED
W_AIR_VEL = 3  # (3) mean air velocity over ground, m/s, NED (where the air moves to)
W_TURB = 6  # turbulence rms (N, or m/s when W_TURB_SPEED)
W_TURB_SPEED = 7  # 1: turbulence is an air speed (the wind was given as speed), 0: a force
W_GUST = 8  # (3) unit-variance gust processes
NW = 11

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO53_INV = 1.0 / 9007199254740992.0


class WindSample(NamedTuple):
    force_ned_n: np.ndarray  # (3,) force on the vehicle, N
    air_velocity_ned_mps: np.ndarray  # (3,) air velocity over ground, m/s (drag acts against v - this)


def heading_vectors(from_heading_rad: np.ndarray) -> np.ndarray:
    """(k, 3) unit NED vectors winds FROM ``from_heading_rad`` (k,) blow along: -(cos h, sin h, 0)."""
    h = np.asarray(from_heading_rad, dtype=np.float64).reshape(-1)
    return np.stack([-np.cos(h), -np.sin(h), np.zeros_like(h)], axis=1)


def heading_vector(from_heading_rad: float) -> np.ndarray:
    """Unit NED vector a wind FROM ``from_heading_rad`` blows along: -(cos h, sin h, 0)."""
    return heading_vectors(np.array([from_heading_rad]))[0]


def vehicle_key(seed: int, index: int) -> np.uint64:
    """Turbulence key of vehicle ``index`` in a simulator seeded with ``seed``."""
    return np.uint64(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, dtype=np.uint64)[0])


@njit(cache=True, error_model="numpy")
def _splitmix64(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(cache=True, error_model="numpy")
def _uniform(key: np.uint64, counter: np.uint64) -> float:
    """Uniform in (0, 1) from (key, counter)."""
    z = _splitmix64(key + counter * _GOLDEN)
    return (float(z >> _S11) + 0.5) * _TWO53_INV


@njit(cache=True, error_model="numpy")
def gust_step(gust: np.ndarray, off: int, key: np.uint64, counter: np.uint64, dt: float) -> None:
    """Advance the three unit-variance gust processes gust[off:off+3] by dt (draw ``counter`` of this key)."""
    base = np.uint64(counter) * np.uint64(4)  # stay in uint64 (mixed int64/uint64 arithmetic would be float)
    u1 = _uniform(key, base)
    u2 = _uniform(key, base + np.uint64(1))
    u3 = _uniform(key, base + np.uint64(2))
    u4 = _uniform(key, base + np.uint64(3))
    r1 = math.sqrt(-2.0 * math.log(u1))
    r2 = math.sqrt(-2.0 * math.log(u3))
    n0 = r1 * math.cos(2.0 * math.pi * u2)
    n1 = r1 * math.sin(2.0 * math.pi * u2)
    n2 = r2 * math.cos(2.0 * math.pi * u4)
    for k in range(3):
        tau = GUST_TIME_CONSTANT_S[k]
        a = math.exp(-dt / tau)
        n = n0 if k == 0 else (n1 if k == 1 else n2)
        gust[off + k] = a * gust[off + k] + math.sqrt(1.0 - a * a) * n


@njit(cache=True, error_model="numpy")
def wind_sample(w: np.ndarray, key: np.uint64, counter: np.uint64, dt: float, force_out: np.ndarray,
                air_out: np.ndarray) -> np.uint64:
    """Mean wind plus gusts for the next step of dt; returns the advanced counter.

    :param w: the vehicle's wind row (W_*), its gust state is advanced
    :param force_out: (3,) force, N, NED (written)
    :param air_out: (3,) air velocity, m/s, NED (written)
    """
    turb = w[W_TURB]
    counter = np.uint64(counter)
    if turb > 0.0:
        gust_step(w, W_GUST, key, counter, dt)
        counter = counter + np.uint64(1)
    for k in range(3):
        force_out[k] = w[W_FORCE + k]
        air_out[k] = w[W_AIR_VEL + k]
        if turb > 0.0:
            g = turb * w[W_GUST + k] * (GUST_VERTICAL_RATIO if k == 2 else 1.0)
            if w[W_TURB_SPEED] != 0.0:
                air_out[k] += g
            else:
                force_out[k] += g
    return counter


# ---------------------------------------------------------------------------------------------------------
# Wind models with the one common method update(t_s, position_ned_m) -> WindSample
# ---------------------------------------------------------------------------------------------------------

class NoWind:
    """Still air."""

    def update(self, t_s: float, position_ned_m: np.ndarray) -> WindSample:
        """:param t_s: simulated time, s  :param position_ned_m: vehicle position (unused)"""
        return WindSample(np.zeros(3), np.zeros(3))


class ConstantForceWind:
    """A constant horizontal force of ``force_n`` newtons coming FROM ``from_heading_rad``.

    :param force_n: magnitude, N (>= 0)
    :param from_heading_rad: the heading the wind comes from, clockwise from north
    """

    def __init__(self, force_n: float, from_heading_rad: float) -> None:
        if not (math.isfinite(force_n) and force_n >= 0.0 and math.isfinite(from_heading_rad)):
            raise ValueError(f"wind force {force_n!r} N must be finite and >= 0, heading {from_heading_rad!r} "
                             "rad finite")
        self.force_ned_n = force_n * heading_vector(from_heading_rad)

    def update(self, t_s: float, position_ned_m: np.ndarray) -> WindSample:
        """:param t_s: simulated time, s  :param position_ned_m: vehicle position (unused)"""
        return WindSample(self.force_ned_n.copy(), np.zeros(3))


class ConstantSpeedWind:
    """Air moving at ``speed_mps`` FROM ``from_heading_rad``; the body-drag model turns it into force.

    :param speed_mps: wind speed, m/s (>= 0)
    :param from_heading_rad: the heading the wind comes from, clockwise from north
    """

    def __init__(self, speed_mps: float, from_heading_rad: float) -> None:
        if not (math.isfinite(speed_mps) and speed_mps >= 0.0 and math.isfinite(from_heading_rad)):
            raise ValueError(f"wind speed {speed_mps!r} m/s must be finite and >= 0, heading "
                             f"{from_heading_rad!r} rad finite")
        self.air_velocity_ned_mps = speed_mps * heading_vector(from_heading_rad)

    def update(self, t_s: float, position_ned_m: np.ndarray) -> WindSample:
        """:param t_s: simulated time, s  :param position_ned_m: vehicle position (unused)"""
        return WindSample(np.zeros(3), self.air_velocity_ned_mps.copy())


class DrydenGusts:
    """Seeded Dryden-type gusts alone (see the module docstring), advanced in steps of ``dt_s``.

    :param intensity: rms, N (force) or m/s (``as_speed``)
    :param seed: simulator seed
    :param index: vehicle index (the stream is derived from (seed, index))
    :param as_speed: gusts are air speed instead of force
    :param dt_s: step of the discrete process, s
    """

    def __init__(self, intensity: float, seed: int = 0, index: int = 0, *, as_speed: bool = False,
                 dt_s: float = 0.01) -> None:
        if not (math.isfinite(intensity) and intensity >= 0.0):
            raise ValueError(f"turbulence intensity {intensity!r} must be finite and >= 0")
        self._row = np.zeros(NW)
        self._row[W_TURB] = intensity
        self._row[W_TURB_SPEED] = 1.0 if as_speed else 0.0
        self._key = vehicle_key(seed, index)
        self._counter = np.uint64(0)
        self._dt_s = dt_s
        self._t_s = 0.0
        self._force = np.zeros(3)
        self._air = np.zeros(3)

    def update(self, t_s: float, position_ned_m: np.ndarray) -> WindSample:
        """Advance the process to ``t_s`` (whole steps) and return the gust.

        :param t_s: simulated time, s (non-decreasing)
        :param position_ned_m: vehicle position (unused: frozen-turbulence advection is not modelled)
        """
        while self._t_s + 0.5 * self._dt_s <= t_s:
            self._counter = np.uint64(wind_sample(self._row, self._key, self._counter, self._dt_s, self._force,
                                                  self._air))
            self._t_s += self._dt_s
        return WindSample(self._force.copy(), self._air.copy())


class SumWind:
    """The sum of several wind models (e.g. a constant force plus gusts)."""

    def __init__(self, *models: object) -> None:
        self.models = models

    def update(self, t_s: float, position_ned_m: np.ndarray) -> WindSample:
        """:param t_s: simulated time, s  :param position_ned_m: vehicle position NED, m"""
        f = np.zeros(3)
        a = np.zeros(3)
        for m in self.models:
            s = m.update(t_s, position_ned_m)
            f += s.force_ned_n
            a += s.air_velocity_ned_mps
        return WindSample(f, a)


WIND_MODELS = (NoWind, ConstantForceWind, ConstantSpeedWind, DrydenGusts, SumWind)
