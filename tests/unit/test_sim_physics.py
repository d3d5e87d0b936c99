"""Physics and closed-loop acceptance of the simulated Tarot T-18, each against a number computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.airframe import TAROT_T18, hover_rotor_speed_radps, max_thrust_n
from sim_bridge.core import BatchSim, SimOptions

M = 10.66  # kg
G = 9.81  # m/s^2
KT = 9.8419e-5  # N s^2


def test_hover_rotor_speed() -> None:
    # by hand: m g = 8 k_T w^2  ->  w = sqrt(10.66 * 9.81 / (8 * 9.8419e-5)) = sqrt(104.5746 / 7.87352e-4)
    #        = sqrt(132818.6) = 364.44 rad/s
    assert hover_rotor_speed_radps() == pytest.approx(364.44, abs=0.01)
    # max thrust: 8 * 9.8419e-5 * 700^2 = 385.8 N
    assert max_thrust_n() == pytest.approx(385.80, abs=0.01)
    # closed loop: holding a hover point, the rotors settle at that speed (drag is zero at rest)
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.step(500)
    w = sim.rotor_speed_radps[0]
    assert np.mean(w) == pytest.approx(364.44, rel=2e-3)
    assert np.ptp(w) < 1.0  # level, no yaw torque: all eight alike
    assert np.linalg.norm(sim.position_ned_m[0] - [0.0, 0.0, -10.0]) < 1e-3


def test_lateral_acceleration_at_full_tilt() -> None:
    # by hand: at the tilt limit theta = ANGLE_MAX = 15 deg = pi/12 with altitude held, T cos(theta) = m g, so
    # the horizontal acceleration is T sin(theta) / m = g tan(pi/12) = 9.81 * 0.267949 = 2.6286 m/s^2.
    # WPNAV_ACCEL is raised to 5 m/s^2 so that the tilt, not the shaping, limits; drag off for the hand calc.
    sim = BatchSim(1, {"WPNAV_ACCEL": 500.0, "WPNAV_SPEED": 2000.0, "PSC_JERK_XY": 20.0},
                   options=SimOptions(body_drag=False))
    sim.reset(position_ned_m=[0.0, 0.0, -20.0], airborne=True)
    sim.set_target(velocity_ned_mps=[15.0, 0.0, 0.0])
    samples = []
    for _ in range(400):
        v0 = sim.velocity_ned_mps[0, 0]
        sim.step(10)
        pitch = sim.euler_rad[0, 1]
        if abs(abs(pitch) - math.pi / 12) < 2e-3:
            samples.append((sim.velocity_ned_mps[0, 0] - v0) / 0.1)
    assert len(samples) > 20, "never reached the tilt limit"
    assert np.median(samples) == pytest.approx(G * math.tan(math.pi / 12), rel=0.02)
    assert np.degrees(np.max(np.abs(sim.euler_rad[0, :2]))) < 15.5  # ANGLE_MAX holds
    assert abs(sim.position_ned_m[0, 2] + 20.0) < 0.3  # and altitude with it


def test_horizontal_speed_saturates_at_wpnav_speed() -> None:
    # by hand: WPNAV_SPEED 300 cm/s -> 3.0 m/s, whatever the target asks (here 10 m/s, and a 60 m jump)
    sim = BatchSim(2)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(0, velocity_ned_mps=[10.0, 0.0, 0.0])
    sim.set_target(1, position_ned_m=[0.0, 60.0, -10.0])
    peak = 0.0
    for _ in range(150):
        sim.step(10)
        peak = max(peak, float(np.linalg.norm(sim.velocity_ned_mps[:, :2], axis=1).max()))
    assert np.linalg.norm(sim.velocity_ned_mps[0, :2]) == pytest.approx(3.0, abs=0.03)
    assert peak < 3.0 * 1.05


def test_position_step_settles_without_overshoot() -> None:
    # by hand: a 10 m step at 3 m/s and 2.5 m/s^2 takes at least 10/3 + 3/2.5 = 4.53 s; allow 8 s to be inside
    # 0.2 m for good; overshoot under 5 % means never beyond 10.5 m.
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(position_ned_m=[10.0, 0.0, -10.0])
    xs = []
    for _ in range(1500):
        sim.step(1)
        xs.append(sim.position_ned_m[0, 0])
    x = np.array(xs)
    assert (x.max() - 10.0) / 10.0 < 0.05
    outside = np.flatnonzero(np.abs(x - 10.0) > 0.2)
    settle_s = (outside[-1] + 1) * 0.01
    assert 10 / 3 + 3 / 2.5 - 0.7 < settle_s < 8.0  # not faster than the kinematics allow (less capture slack)


@pytest.mark.parametrize("heading_deg", [0, 45, 90, 135, 180, 225, 270, 315])
def test_holds_hover_point_in_steady_wind(heading_deg: int) -> None:
    # by hand: 5 N against 104.57 N of weight needs a lean of atan(5 / 104.57) = 2.737 deg towards the wind;
    # with a working integrator the steady-state position error is zero (here: < 0.1 m after settling).
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_wind(force_n=5.0, from_heading_rad=math.radians(heading_deg))
    sim.step(2000)
    worst = 0.0
    for _ in range(50):
        sim.step(10)
        worst = max(worst, float(np.linalg.norm(sim.position_ned_m[0, :2])))
    assert worst < 0.1
    roll, pitch, _ = sim.euler_rad[0]
    tilt = math.degrees(math.acos(math.cos(roll) * math.cos(pitch)))
    assert tilt == pytest.approx(math.degrees(math.atan(5.0 / (M * G))), abs=0.02)
    # leaning into the wind: the thrust's horizontal part points at the wind's source
    h = math.radians(heading_deg)
    thrust_dir_ne = np.array([-math.sin(pitch), math.sin(roll)])  # small-angle, yaw 0: forward = -pitch
    assert thrust_dir_ne @ np.array([math.cos(h), math.sin(h)]) > 0.0


def test_quaternion_norm_stays_one() -> None:
    sim = BatchSim(3, seed=5)
    sim.reset(position_ned_m=[0.0, 0.0, -15.0], airborne=True)
    sim.set_turbulence(intensity=3.0)
    sim.set_target(0, position_ned_m=[20.0, -10.0, -25.0], yaw_rate_radps=0.7)
    sim.set_target(1, velocity_ned_mps=[3.0, 3.0, 0.5], yaw_rad=2.5)
    sim.set_target(2, position_ned_m=[-5.0, 5.0, -15.0], yaw_rad=-3.0)
    worst = 0.0
    for _ in range(200):
        sim.step(10)
        worst = max(worst, float(np.max(np.abs(np.linalg.norm(sim.quaternion, axis=1) - 1.0))))
    assert worst < 1e-12


def test_ground_contact_rests_and_does_not_sink() -> None:
    sim = BatchSim(1)
    sim.step(300)  # disarmed on the ground: gravity pushes, the ground holds
    assert sim.position_ned_m[0, 2] == 0.0 and sim.landed[0]
    sim.arm()
    sim.step(200)  # idle on the ground
    assert sim.position_ned_m[0, 2] == 0.0 and sim.landed[0]
    assert np.allclose(sim.rotor_speed_radps[0], 0.10 * 700.0, rtol=1e-3)  # MOT_SPIN_ARM
    sim.set_target(position_ned_m=[0.0, 0.0, -5.0])
    sim.step(1000)
    assert not sim.landed[0] and sim.position_ned_m[0, 2] == pytest.approx(-5.0, abs=0.05)
    # descend in velocity control (LAND style: xy position, z velocity) until the land detector trips
    sim.set_target(position_ned_m=[0.0, 0.0, np.nan], velocity_ned_mps=[0.0, 0.0, 0.5])
    for _ in range(3000):
        sim.step(1)
        assert sim.position_ned_m[0, 2] <= 0.0
        if sim.landed[0]:
            break
    assert sim.landed[0] and sim.armed[0]
    xy = sim.position_ned_m[0, :2].copy()
    sim.step(300)  # no skating, no sinking
    assert sim.position_ned_m[0, 2] == 0.0
    assert np.array_equal(sim.position_ned_m[0, :2], xy)


def test_free_fall_without_ground_follows_g() -> None:
    # by hand: disarmed and without drag, z(t) = z0 + g t^2 / 2: after 1 s, 4.905 m lower (RK4 is exact here)
    sim = BatchSim(1, options=SimOptions(motor_lag=False, body_drag=False, ground_contact=False))
    sim.reset(position_ned_m=[0.0, 0.0, -100.0], airborne=True)
    sim.disarm()
    sim.step(100)
    assert sim.position_ned_m[0, 2] == pytest.approx(-100.0 + 0.5 * G, abs=1e-9)


def test_motor_lag_time_constant() -> None:
    # by hand: first-order lag, tau = 0.05 s: after one tau the rotor has covered 1 - e^-1 = 63.2 % of a step
    tau = TAROT_T18["motor_time_constant_s"]
    sim = BatchSim(1, options=SimOptions(ground_contact=False))
    sim.reset(position_ned_m=[0.0, 0.0, -100.0], airborne=True)
    w0 = sim.rotor_speed_radps[0, 0]
    sim.command_rotors(rotor_speed_radps=np.full(8, w0 + 100.0))
    sim.step(int(round(tau / 0.01)))
    assert sim.rotor_speed_radps[0, 0] - w0 == pytest.approx(100.0 * (1 - math.exp(-1.0)), rel=1e-9)


def test_allocation_keeps_roll_and_thrust_before_yaw() -> None:
    from sim_bridge.airframe import rotor_geometry
    from sim_bridge.physics import LIMIT_RP, LIMIT_YAW, allocate, mixer_matrix

    geom = rotor_geometry()
    kd = TAROT_T18["k_drag_nms2"]
    mix = mixer_matrix(geom, KT, kd)
    f_min, f_max = KT * (0.15 * 700) ** 2, KT * 700.0**2
    out = np.empty(8)

    def wrench(w: np.ndarray) -> np.ndarray:
        f = KT * w**2
        return np.array([f.sum(), -(geom[:, 1] * f).sum(), (geom[:, 0] * f).sum(), (geom[:, 2] * kd * w**2).sum()])

    # unsaturated: the allocation is exact
    flags = allocate(120.0, 5.0, -3.0, 0.5, mix, f_min, f_max, KT, out)
    assert flags == 0
    assert np.allclose(wrench(out), [120.0, 5.0, -3.0, 0.5], atol=1e-9)
    # a yaw demand beyond the headroom is cut, roll and thrust are delivered exactly
    # (200 N share 25 N per rotor; 40 N m of roll moves the outer rotors by +-14.5 N: fits under 48.2 N;
    #  3 N m of yaw would move every rotor by +-20 N: does not)
    flags = allocate(200.0, 40.0, 0.0, 3.0, mix, f_min, f_max, KT, out)
    assert flags & LIMIT_YAW and not flags & LIMIT_RP
    got = wrench(out)
    assert got[0] == pytest.approx(200.0) and got[1] == pytest.approx(40.0) and 0.0 < got[3] < 3.0
    # a roll demand beyond the range is scaled, and the thrust moves to make room for what remains
    flags = allocate(200.0, 200.0, 0.0, 0.0, mix, f_min, f_max, KT, out)
    assert flags & LIMIT_RP
    assert np.isclose(KT * out.max() ** 2, f_max) and np.isclose(KT * out.min() ** 2, f_min)


def test_random_targets_and_winds_in_the_box_are_all_reached() -> None:
    # 64 seeded scenarios: start anywhere in the paper's 20 m box with up to 1 m/s, target anywhere in it,
    # wind 0-5 N from anywhere. By hand: the longest diagonal of a 20 m box, 34.6 m, takes at most
    # ~34.6 / 2.5 (vertical speed) + margins < 25 s; after 40 s every vehicle must hold its target within 0.1 m.
    rng = np.random.default_rng(1234)
    n = 64
    start = rng.uniform(-10, 10, (n, 3)) + [0.0, 0.0, -20.0]
    target = rng.uniform(-10, 10, (n, 3)) + [0.0, 0.0, -20.0]
    sim = BatchSim(n, seed=7)
    sim.reset(position_ned_m=start, velocity_ned_mps=rng.uniform(-1, 1, (n, 3)), yaw_rad=rng.uniform(-3, 3, n),
              airborne=True)
    sim.set_wind(force_n=rng.uniform(0, 5, n), from_heading_rad=rng.uniform(0, 2 * math.pi, n))
    sim.set_target(position_ned_m=target)
    sim.step(4000)
    err = np.linalg.norm(sim.position_ned_m - target, axis=1)
    assert np.all(np.isfinite(sim.position_ned_m)) and err.max() < 0.1, err.max()
    assert np.degrees(np.abs(sim.euler_rad[:, :2])).max() < 15.0
