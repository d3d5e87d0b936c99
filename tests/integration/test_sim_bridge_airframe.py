"""sim-bridge flying another airframe: `--airframe octa_3kg.yaml --params octa_3kg.parm` is ArduPilot SITL's 3 kg
octa with Copter's defaults, seen only through MAVLink over loopback (lock-step, so it is quick and deterministic)."""

from __future__ import annotations

import math
import subprocess
import sys

from sim_bridge.airframe import AIRFRAMES_DIR, OCTA_3KG_PATH, hover_rotor_speed_radps, load_airframe
from tests.simproc import REPO_ROOT, SimBridge, advance, command_long, recv_match_deadline

GUIDED = 4
MASK_POSITION = 0x0DF8
LOCAL_POSITION_NED, SERVO_OUTPUT_RAW = 32, 36


def _param(conn, name: str) -> float:
    conn.mav.param_request_read_send(conn.target_system, 1, name.encode(), -1)
    return recv_match_deadline(conn, "PARAM_VALUE", 5.0, condition=lambda m: m.param_id == name).param_value


def test_octa_answers_copter_defaults_and_flies_a_guided_hop() -> None:
    with SimBridge("--airframe", str(OCTA_3KG_PATH), "--params", str(AIRFRAMES_DIR / "octa_3kg.parm"),
                   lockstep=True, seed=1) as sim:
        conn = sim.connect(send_heartbeat=False)
        assert _param(conn, "ANGLE_MAX") == 3000.0
        assert _param(conn, "WPNAV_SPEED") == 1000.0
        assert _param(conn, "PSC_VELXY_P") == 2.0  # Copter's, not the T-18's tuned 3.0
        conn.mav.param_request_list_send(conn.target_system, 1)  # ArduPilot answers with its banner first
        frame = recv_match_deadline(conn, "STATUSTEXT", 5.0, condition=lambda m: m.text.startswith("Frame:"))
        assert frame.text == "Frame: OCTA (Generic 3 kg octocopter, simulated)"
        for msg_id, hz in ((LOCAL_POSITION_NED, 10), (SERVO_OUTPUT_RAW, 10)):
            assert command_long(conn, 511, [msg_id, 1e6 / hz]).result == 0
        assert command_long(conn, 176, [1, GUIDED]).result == 0
        advance(conn, 3.0)
        assert command_long(conn, 400, [1]).result == 0
        assert command_long(conn, 22, [0, 0, 0, 0, 0, 0, 5]).result == 0
        advance(conn, 10.0)
        conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, MASK_POSITION, 8.0, 0.0, -5.0,
                                                    0, 0, 0, 0, 0, 0, 0, 0)
        msgs = advance(conn, 12.0)
        pos = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"][-1]
        servo = [m for m in msgs if m.get_type() == "SERVO_OUTPUT_RAW"][-1]
        assert math.hypot(pos.x - 8.0, pos.y) < 0.2 and abs(pos.z + 5.0) < 0.2, pos
        # hovering at the octa's rotor speed (562 rad/s of 900), not the T-18's (364 of 700)
        octa = load_airframe(OCTA_3KG_PATH)
        expected_us = 1000 + 1000 * hover_rotor_speed_radps(octa) / octa["rotor_speed_max_radps"]
        assert abs(servo.servo1_raw - expected_us) < 15, (servo.servo1_raw, expected_us)


def test_bad_airframe_file_is_refused_in_one_line(tmp_path) -> None:
    bad = tmp_path / "heavy.yaml"
    bad.write_text(OCTA_3KG_PATH.read_text().replace("mass_kg: 3.0", "mass_kg: -3.0"))
    proc = subprocess.run([sys.executable, "-m", "sim_bridge", "--airframe", str(bad)], cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "heavy.yaml" in lines[0] and "'mass_kg'" in lines[0], proc.stderr


def test_airframe_without_its_parm_is_warned_about() -> None:
    with SimBridge("--airframe", str(OCTA_3KG_PATH), lockstep=True) as sim:
        sim.connect(send_heartbeat=False)
        assert "MOT_THST_HOVER 0.271 but Generic 3 kg octocopter" in sim.log_text()
    with SimBridge("--airframe", str(OCTA_3KG_PATH), "--params", str(AIRFRAMES_DIR / "octa_3kg.parm"),
                   lockstep=True) as sim:
        sim.connect(send_heartbeat=False)
        assert "MOT_THST_HOVER" not in sim.log_text()
