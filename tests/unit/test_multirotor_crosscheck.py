"""Cross-check of our Tarot T-18 against the paper's simulator (multirotor 0.5.0, models/tarott18.py).

Same airframe, same eight rotor speeds held open loop for 1 s from a level hover at rest; both without motor
lag, body drag or ground (multirotor has none of them). Frames: multirotor is z-up (x forward, y left, z up,
for body and world alike), ours NED/FRD, so x' = x, y' = -y, z' = -z, roll' = roll, pitch' = -pitch,
yaw' = -yaw.

Where they differ and why: multirotor rounds its state to 1e-4 after every step (and its derivative to 1e-3)
and computes in float32 (SimulationParams dtype of tarott18.py). Quantities that grow by less than ~1e-3 per
step — here altitude and yaw — accumulate that quantisation: ~10 % of their (small) final values. Its own
equations integrated without the rounding, in float64, agree with ours to 1e-7 relative, which shows the
models are the same; the stock model agrees within 5 % on the large quantities and within the rounding
bound on the small ones.
"""

from __future__ import annotations

import multirotor.coords
import multirotor.helpers
import multirotor.physics
import multirotor.simulation
import numpy as np
import pytest
from multirotor.models.tarott18 import SP, VP  # multirotor==0.5.0, a dev dependency: no silent skip
from multirotor.simulation import Multirotor
from multirotor.vehicle import SimulationParams
from numba.core.dispatcher import Dispatcher
from scipy.integrate import odeint

from sim_bridge.airframe import hover_rotor_speed_radps
from sim_bridge.core import BatchSim, SimOptions

N_STEPS = 100  # 1 s at dt = 0.01 s
DT = 0.01


def _speeds() -> np.ndarray:
    # a pattern that rolls, pitches, yaws and climbs a little: +-0.4 % around hover, +0.5 rad/s overall
    pattern = np.array([1.0, 0.6, -0.4, -0.8, -0.2, 0.3, 0.9, 0.1])
    return hover_rotor_speed_radps() * (1.0 + 0.004 * pattern) + 0.5


def _ours(speeds: np.ndarray) -> np.ndarray:
    """(N_STEPS, 6): x, y, z, roll, pitch, yaw in multirotor's z-up convention."""
    sim = BatchSim(1, options=SimOptions(motor_lag=False, body_drag=False, ground_contact=False))
    sim.reset(position_ned_m=[0.0, 0.0, -100.0], airborne=True)
    sim.command_rotors(rotor_speed_radps=speeds)
    out = []
    for _ in range(N_STEPS):
        sim.step(1)
        p = sim.position_ned_m[0] - np.array([0.0, 0.0, -100.0])
        e = sim.euler_rad[0]
        out.append([p[0], -p[1], -p[2], e[0], -e[1], -e[2]])
    return np.array(out)


def _multirotor_stock(speeds: np.ndarray) -> np.ndarray:
    mr = Multirotor(VP, SP)
    out = []
    for _ in range(N_STEPS):
        st = np.asarray(mr.step_speeds(speeds.astype(np.float32)), dtype=float)
        out.append(np.r_[st[0:3], st[6:9]])
    return np.array(out)


def _multirotor_exact(speeds: np.ndarray) -> np.ndarray:
    """multirotor's own derivative (dxdt_speeds), float64, integrated tightly without its state rounding."""
    mr = Multirotor(VP, SimulationParams(dt=DT, g=9.81, dtype=np.float64))
    mr.dxdt_decimals = 15  # its derivative rounding, made inert
    x = np.zeros(12)
    out = []
    for _ in range(N_STEPS):
        x = odeint(mr.dxdt_speeds, x, (0.0, DT), args=(speeds, 0.0, 0.0), rtol=1e-10, atol=1e-11, tfirst=True)[-1]
        out.append(np.r_[x[0:3], x[6:9]])
    return np.array(out)


@pytest.fixture(scope="module")
def runs() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = _speeds()
    # multirotor's @njit functions carry no cache=True, so every process compiled them anew (~10-30 s, most of
    # this file's time); its own Python functions compute the same numbers bit for bit in 100 steps and 1 s
    mp = pytest.MonkeyPatch()
    for mod in (multirotor.coords, multirotor.physics, multirotor.simulation, multirotor.helpers):
        for name, value in list(vars(mod).items()):
            if isinstance(value, Dispatcher):
                mp.setattr(mod, name, value.py_func)
    try:
        return _ours(s), _multirotor_stock(s), _multirotor_exact(s)
    finally:
        mp.undo()


def test_motion_is_large_enough_to_compare(runs) -> None:
    ours, _, _ = runs
    # the check is meaningful only if the vehicle really moved and turned
    assert abs(ours[-1, 1]) > 0.2 and abs(ours[-1, 3]) > 0.3 and abs(ours[-1, 4]) > 0.1


def test_same_equations_agree_to_1e_6(runs) -> None:
    ours, _, exact = runs
    rel = np.abs(ours[-1] - exact[-1]) / np.abs(exact[-1])
    assert np.all(rel < 1e-6), rel
    # and along the whole second, not just at the end
    assert np.max(np.abs(ours - exact)) < 1e-6


def test_stock_model_within_5_percent_on_large_quantities(runs) -> None:
    ours, stock, _ = runs
    for k, name in [(0, "x"), (1, "y"), (3, "roll"), (4, "pitch")]:
        rel = abs(ours[-1, k] - stock[-1, k]) / abs(stock[-1, k])
        assert rel < 0.05, f"{name}: ours {ours[-1, k]:.5f} multirotor {stock[-1, k]:.5f} ({100 * rel:.1f} %)"


def test_stock_model_small_quantities_within_its_rounding_bound(runs) -> None:
    ours, stock, _ = runs
    # Bound of multirotor's quantisation on a quantity integrated twice over N steps:
    #   state rounded to 1e-4: a rate error of up to 0.5e-4 per step accumulates to k * 0.5e-4 after k steps,
    #   giving an angle/position error up to sum_k k * 0.5e-4 * dt = 0.5e-4 * dt * N^2 / 2 = 2.5e-3,
    #   plus the rounding of the angle/position itself, up to 0.5e-4 per step: 5e-3;
    #   derivative rounded to 1e-3: acceleration error 0.5e-3 -> 0.5 * 0.5e-3 * (1 s)^2 = 2.5e-4.
    bound = 0.5e-4 * DT * N_STEPS**2 / 2 + 0.5e-4 * N_STEPS + 0.5 * 0.5e-3 * (N_STEPS * DT) ** 2
    assert bound == pytest.approx(7.75e-3)
    for k, name in [(2, "altitude"), (5, "yaw")]:
        assert abs(ours[-1, k] - stock[-1, k]) < bound, name
        # and both agree on the sign and order of magnitude
        assert np.sign(ours[-1, k]) == np.sign(stock[-1, k])
        assert 0.5 < ours[-1, k] / stock[-1, k] < 1.5
