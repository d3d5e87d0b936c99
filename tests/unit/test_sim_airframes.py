"""Airframe files: they load and are checked field by field, the T-18 file is today's T-18 bit for bit, and the
3 kg octa (ArduPilot SITL's `octa` model) hovers at SITL's hover throttle and flies."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from sim_bridge import airframe as af
from sim_bridge.core import BatchSim
from sim_bridge.params import read_parm

OCTA_PARM = af.AIRFRAMES_DIR / "octa_3kg.parm"


def _t18_as_coded_before_files() -> dict[str, object]:
    """The T-18 as sim_bridge/airframe.py computed it before airframes became files ([mr] numbers)."""
    mr_angles = np.linspace(0.0, -2.0 * np.pi, num=8, endpoint=False) + 0.375 * np.pi
    clockwise = np.array([-1, 1, -1, 1, -1, 1, -1, 1], dtype=np.float64)
    return {
        "name": "Tarot T-18 octorotor (flat X8)", "mass_kg": 10.66, "inertia_diag_kgm2": (0.2206, 0.2206, 0.4238),
        "gravity_mpss": 9.81, "n_rotors": 8, "arm_length_m": 0.635,
        "arm_angle_frd_rad": tuple(float(a) for a in -mr_angles),
        "yaw_torque_sign": tuple(float(-c) for c in clockwise), "k_thrust_ns2": 9.8419e-5,
        "k_drag_nms2": 1.8503e-6, "rotor_speed_max_radps": 700.0, "motor_time_constant_s": 0.05,
        "drag_linear_ns_per_m": (0.5, 0.5, 1.0), "drag_quadratic_ns2_per_m2": (0.0, 0.0, 0.0),
        "angular_drag_nms_per_rad": 0.0, "ground_friction_speed_mps": 0.0,
    }


def test_t18_file_is_the_coded_t18_exactly() -> None:
    assert af.load_airframe(af.TAROT_T18_PATH) == _t18_as_coded_before_files()


def _seeded_flight(sim: BatchSim) -> np.ndarray:
    sim.reset(position_ned_m=[[0.0, 0.0, -10.0], [3.0, -2.0, -8.0]], airborne=True)
    sim.set_target(position_ned_m=[[10.0, 5.0, -12.0], [-6.0, 4.0, -9.0]], yaw_rad=0.4)
    sim.set_wind(force_n=[5.0, 2.0], from_heading_rad=[0.3, 2.0])
    sim.set_turbulence(intensity=1.0)
    track = []
    for _ in range(40):
        sim.step(25)
        track.append(np.concatenate([sim.position_ned_m, sim.quaternion, sim.rotor_speed_radps], axis=1))
    return np.array(track)


def test_batchsim_with_the_t18_file_flies_as_the_default_bit_for_bit() -> None:
    default = _seeded_flight(BatchSim(2, seed=5))
    from_file = _seeded_flight(BatchSim(2, seed=5, airframe=af.TAROT_T18_PATH))
    as_coded = _seeded_flight(BatchSim(2, seed=5, airframe=_t18_as_coded_before_files()))
    assert np.array_equal(default, from_file)
    assert np.array_equal(default, as_coded)
    assert not np.array_equal(default, _seeded_flight(BatchSim(2, seed=5, airframe=af.OCTA_3KG_PATH)))


def _write(tmp_path, fields: dict) -> str:
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(fields))
    return str(p)


@pytest.mark.parametrize(("change", "named"), [
    ({"mass_kg": -1.0}, "'mass_kg'"),
    ({"mass_kg": "heavy"}, "'mass_kg'"),
    ({"inertia_diag_kgm2": [0.1, 0.1]}, "'inertia_diag_kgm2'"),
    ({"arm_angle_frd_rad": [0.0] * 7 + [float("nan")]}, "'arm_angle_frd_rad'"),
    ({"yaw_torque_sign": [1, 1, 1, 1, 1, 1, 1, -1]}, "'yaw_torque_sign'"),
    ({"yaw_torque_sign": [2, -2, 1, -1, 1, -1, 1, -1]}, "'yaw_torque_sign'"),
    ({"n_rotors": 6}, "'n_rotors'"),
    ({"motor_time_constant_s": 0.0}, "'motor_time_constant_s'"),
    ({"drag_linear_ns_per_m": [0.5, -0.5, 1.0]}, "'drag_linear_ns_per_m'"),
    ({"k_thrust_ns2": 1e-7}, "'k_thrust_ns2'"),  # cannot lift itself
    ({"mass_kgg": 3.0}, "'mass_kgg'"),  # a typo is an unknown field, not silently ignored
])
def test_bad_field_is_refused_in_one_line_naming_file_and_field(tmp_path, change: dict, named: str) -> None:
    fields = {k: list(v) if isinstance(v, tuple) else v for k, v in af.TAROT_T18.items()}
    fields.update(change)
    path = _write(tmp_path, fields)
    with pytest.raises(ValueError) as err:
        af.load_airframe(path)
    msg = str(err.value)
    assert "\n" not in msg and path in msg and named in msg, msg
    with pytest.raises(ValueError, match="bad.yaml"):
        BatchSim(1, airframe=path)


def test_missing_field_missing_file_and_broken_yaml_are_named(tmp_path) -> None:
    fields = {k: list(v) if isinstance(v, tuple) else v for k, v in af.TAROT_T18.items()}
    del fields["k_drag_nms2"]
    with pytest.raises(ValueError, match=r"bad.yaml: missing airframe field 'k_drag_nms2'"):
        af.load_airframe(_write(tmp_path, fields))
    with pytest.raises(ValueError, match="nope.yaml"):
        af.load_airframe(tmp_path / "nope.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("mass_kg: [1, 2\n")
    with pytest.raises(ValueError, match="broken.yaml.*not valid YAML"):
        af.load_airframe(broken)


def test_every_shipped_airframe_loads_and_cites_a_source_on_every_field() -> None:
    files = sorted(af.AIRFRAMES_DIR.glob("*.yaml"))
    assert {p.name for p in files} >= {"tarot_t18.yaml", "octa_3kg.yaml"}
    for path in files:
        af.load_airframe(path)
        for line in path.read_text().splitlines():
            if line and not line.startswith("#") and not line.startswith("name:"):
                assert "# [" in line or "# issue" in line, f"{path.name}: no source on {line!r}"


def test_octa_hovers_at_sitl_hover_throttle() -> None:
    octa = af.load_airframe(af.OCTA_3KG_PATH)
    assert af.hover_throttle(octa) == pytest.approx(0.39, abs=1e-9)  # SIM_Frame default_model.hoverThrOut
    sim = BatchSim(1, read_parm(OCTA_PARM), seed=0, airframe=af.OCTA_3KG_PATH)
    sim.arm()
    sim.set_target(position_ned_m=[0.0, 0.0, -5.0])
    sim.step(2000)  # 20 s: climb and settle
    assert sim.position_ned_m[0, 2] == pytest.approx(-5.0, abs=0.02)
    throttles = []
    for _ in range(100):
        sim.step(1)
        throttles.append(sim.throttle[0])
    # ArduPilot SITL learnt MOT_THST_HOVER 0.379 in the recorded session (reference/ardupilot-sitl-octa.jsonl)
    assert np.mean(throttles) == pytest.approx(0.379, rel=0.04)


def test_octa_parm_is_copter_defaults_and_overrides_the_t18_tuning() -> None:
    values = read_parm(OCTA_PARM)
    assert values["ANGLE_MAX"] == 3000.0 and values["WPNAV_SPEED"] == 1000.0 and values["WPNAV_ACCEL"] == 250.0
    assert values["PSC_POSXY_P"] == 1.0 and values["PSC_VELXY_P"] == 2.0 and values["PSC_VELXY_I"] == 1.0
    assert values["ATC_RAT_RLL_P"] == 0.135 and values["ATC_RAT_PIT_D"] == 0.0036
    sim = BatchSim(1, values, airframe=af.OCTA_3KG_PATH)
    assert sim.params["PSC_VELXY_P"] == 2.0  # default.parm's T-18 value (3.0) is not left in force
