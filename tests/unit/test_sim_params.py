"""ArduPilot-named parameters: table, SI conversion, .parm files, rejection of bad names and values."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_bridge import params
from sim_bridge.core import BatchSim


def test_every_spec_is_complete_and_in_range() -> None:
    for spec in params.SPECS.values():
        assert len(spec.name) <= 16, spec.name  # MAVLink param_id limit
        assert spec.description and spec.low <= spec.default <= spec.high, spec.name
        assert spec.si_factor > 0.0
    assert len(params.PARAM_NAMES) == len(set(params.PARAM_NAMES))


def test_issue_parameters_exist() -> None:
    for name in ("PSC_POSXY_P", "PSC_VELXY_P", "PSC_VELXY_I", "PSC_VELXY_D", "PSC_VELXY_IMAX", "PSC_POSZ_P",
                 "PSC_VELZ_P", "PSC_ACCZ_P", "PSC_ACCZ_I", "ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P",
                 "ATC_RAT_RLL_P", "ATC_RAT_RLL_I", "ATC_RAT_RLL_D", "ATC_RAT_PIT_P", "ATC_RAT_PIT_I",
                 "ATC_RAT_PIT_D", "ATC_RAT_YAW_P", "ATC_RAT_YAW_I", "ANGLE_MAX", "WPNAV_SPEED", "WPNAV_ACCEL",
                 "PSC_JERK_XY", "SIM_POS_RATE_HZ", "SIM_ATT_RATE_HZ"):
        assert name in params.SPECS, name


def test_si_conversion_of_the_paper_limits() -> None:
    si = dict(zip(params.PARAM_NAMES, params.to_si(params.ardupilot_defaults()), strict=True))
    assert si["ANGLE_MAX"] == pytest.approx(math.pi / 12)  # 1500 cd
    assert si["WPNAV_SPEED"] == pytest.approx(3.0)  # 300 cm/s
    assert si["WPNAV_ACCEL"] == pytest.approx(2.5)  # 250 cm/s/s
    assert si["PSC_VELXY_IMAX"] == pytest.approx(10.0)  # 1000 cm/s/s
    assert si["ATC_ACCEL_R_MAX"] == pytest.approx(math.radians(1100.0))  # 110000 cd/s/s
    assert si["PSC_ACCZ_P"] == pytest.approx(0.05)  # 0.5 per-mille throttle per cm/s/s -> per m/s/s


def test_parm_round_trip_exact(tmp_path: Path) -> None:
    values = params.default_params()
    values["PSC_VELXY_P"] = 1.2345678901234567
    f = tmp_path / "gains.parm"
    params.write_parm(f, values, header=["round trip"])
    back = params.read_parm(f)
    assert back == values
    sim = BatchSim(1, back)
    assert sim.params == values


def test_parm_formats_and_comments() -> None:
    text = "# a comment\n\nPSC_POSXY_P,1.5\nPSC_VELXY_P 2.5   # trailing comment\nANGLE_MAX\t2000\n"
    assert params.parse_parm(text) == {"PSC_POSXY_P": 1.5, "PSC_VELXY_P": 2.5, "ANGLE_MAX": 2000.0}


def test_malformed_parm_names_file_and_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.parm"
    f.write_text("PSC_POSXY_P,1.0\nPSC_VELXY_P\n")
    with pytest.raises(ValueError, match=r"bad.parm:2"):
        params.read_parm(f)
    f.write_text("PSC_POSXY_P,one\n")
    with pytest.raises(ValueError, match=r"bad.parm:1.*PSC_POSXY_P"):
        params.read_parm(f)
    f.write_text("PSC_POSXY_P,1.0\nNOT_A_PARAM,3\n")
    with pytest.raises(ValueError, match=r"bad.parm.*NOT_A_PARAM"):
        params.read_parm(f)


@pytest.mark.parametrize("updates, named", [
    ({"PSC_POSXY_Q": 1.0}, "PSC_POSXY_Q"),
    ({"ANGLE_MAX": 50.0}, "ANGLE_MAX"),
    ({"PSC_VELXY_P": float("nan")}, "PSC_VELXY_P"),
    ({"WPNAV_SPEED": "fast"}, "WPNAV_SPEED"),
    ({"ATC_RAT_RLL_P": -0.1, "FOO": 1.0}, "ATC_RAT_RLL_P.*FOO"),
])
def test_bad_names_and_values_rejected_with_their_names(updates: dict, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        params.validate(updates)
    with pytest.raises(ValueError, match=named):
        BatchSim(1, updates)


def test_shipped_default_parm_loads_and_differs_only_where_tuned() -> None:
    shipped = params.read_parm(params.DEFAULT_PARM_PATH)
    assert shipped, "default.parm is empty"
    merged = params.default_params()
    ap = params.ardupilot_defaults()
    assert {k for k in merged if merged[k] != ap[k]} <= set(shipped)
    assert np.all(np.isfinite(list(merged.values())))


def test_sim_bridge_names_a_bad_parameter_file_once(tmp_path, capsys) -> None:
    """`sim-bridge --params F` with a value the simulator cannot fly: exit 2 and one line naming the file, the
    parameter and its range ("bad parameters" said once)."""
    from sim_bridge.cli import main

    bad = tmp_path / "bad.parm"
    bad.write_text("WPNAV_SPEED 0\n")
    assert main(["--params", str(bad), "--listen", "udpin:127.0.0.1:0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"sim-bridge: bad parameters in {bad}: WPNAV_SPEED=0 outside [20, 2000] cm/s", err
