"""sim-bridge answers the session of the reference recording the way ArduPilot Copter SITL answered it.

`../shared/reference/ardupilot-sitl-octa.jsonl` (beside the repository) is a real ArduPilot Copter 4.6
SITL conversation recorded from the ground-station side. This module drives a lock-step sim-bridge
through the same session (connect, AUTOPILOT_VERSION, the same SET_MESSAGE_INTERVAL requests, two
PARAM_REQUEST_READs and the full list, GUIDED, arming retried until the position estimate allows, take-off
to 10 m, a LOCAL_NED target, a BODY_OFFSET_NED target, a velocity target left to time out, a target in an
unsupported frame, an unknown command, a mission upload and download, LAND) and compares the shape of
every answer with the recording: message set and rates, HEARTBEAT fields, COMMAND_ACK results, STATUSTEXT
wording, PARAM_VALUE indexing, mission protocol order, POSITION_TARGET_* contents, landed state.
The airframes differ (SITL's 3 kg model vs the Tarot T-18), so dynamics are compared only loosely.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from tests.interop.mavdriver import (
    GUIDED,
    LAND,
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    MASK_POSITION,
    MASK_VELOCITY,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    SAFETY_ARMED,
    Driver,
    speed_mps,
)
from tests.simproc import REPO_ROOT, SimBridge

REFERENCE_DIR = Path(REPO_ROOT).parent / "shared" / "reference"
REFERENCE_FILE = REFERENCE_DIR / "ardupilot-sitl-octa.jsonl"
GCS_SYSID, GCS_COMPID = 255, 190
MISSION_REQUEST_ID = 40  # MISSION_REQUEST (deprecated float variant) — what ArduPilot asks with on upload
MAV_PROTOCOL_CAPABILITY = {"MISSION_INT": 4, "COMMAND_INT": 8, "SET_POSITION_TARGET_LOCAL_NED": 128,
                           "SET_POSITION_TARGET_GLOBAL_INT": 256, "MAVLINK2": 8192}


# --- the recording ---------------------------------------------------------------------------------------
def _nan_aware(value: Any) -> Any:
    return float("nan") if value == "nan" else value


def load_reference() -> list[dict[str, Any]]:
    """The recorded rows; fails (never skips) when the shared reference is not beside the repository."""
    if not REFERENCE_FILE.is_file():
        pytest.fail(
            f"reference recording missing: expected {REFERENCE_FILE} (the shared/ directory beside the "
            f"repository clone, resolved from {REPO_ROOT}); the conformance tests cannot run without it"
        )
    rows = []
    with REFERENCE_FILE.open() as fh:
        for line in fh:
            row = json.loads(line)
            row["msg"] = {k: _nan_aware(v) for k, v in row["msg"].items()}
            rows.append(row)
    return rows


@pytest.fixture(scope="module")
def reference() -> list[dict[str, Any]]:
    return load_reference()


def ref_in(rows: list[dict[str, Any]], mtype: str | None = None) -> list[dict[str, Any]]:
    return [r["msg"] for r in rows if r["dir"] == "in" and (mtype is None or r["msg"]["mavpackettype"] == mtype)]


def ref_out(rows: list[dict[str, Any]], mtype: str) -> list[dict[str, Any]]:
    return [r["msg"] for r in rows if r["dir"] == "out" and r["msg"]["mavpackettype"] == mtype]


def distinct_in_order(values: list[Any]) -> list[Any]:
    out: list[Any] = []
    for v in values:
        if not out or out[-1] != v:
            out.append(v)
    return out


# --- the session, driven once per module, phase by phase ----------------------------------------------------
class Session:
    """The reference session against one lock-step sim-bridge; phases run on demand, in order, once."""

    # The recording's order, except that the parameter download (which needs no state) moves after take-off:
    # sim-bridge compresses SITL's 41 s start-up, so arming must be tried early to meet the refusal window.
    PHASES = ("connect", "requests", "guided_arm", "takeoff", "params", "local_target", "body_offset",
              "velocity", "unsupported_frame", "unknown_command", "mission", "land")

    def __init__(self, sim: SimBridge, reference_rows: list[dict[str, Any]]) -> None:
        self.sim = sim
        self.ref = reference_rows
        self.drv: Driver | None = None
        self.results: dict[str, BaseException | None] = {}
        self.marks: dict[str, int] = {}  # log cursor at the start of each phase
        self.times: dict[str, float] = {}  # simulated time at the start of each phase
        self.data: dict[str, Any] = {}

    def require(self, phase: str) -> Driver:
        for name in self.PHASES:
            if name not in self.results:
                try:
                    if self.drv is not None:
                        self.marks[name] = self.drv.mark()
                        self.times[name] = self.drv.t_s
                    getattr(self, f"_{name}")()
                    self.results[name] = None
                except Exception as err:  # recorded, re-raised for every later test that needs it
                    self.results[name] = err
            if self.results[name] is not None:
                if name == phase:
                    raise self.results[name]
                pytest.fail(f"session phase '{phase}' not reached: phase '{name}' failed: {self.results[name]}")
            if name == phase:
                assert self.drv is not None
                return self.drv
        raise KeyError(phase)

    def between(self, first: str, until: str | None = None) -> list:
        """Log entries from the start of phase ``first`` to the start of ``until`` (or the end)."""
        assert self.drv is not None
        end = self.marks.get(until, len(self.drv.log)) if until else len(self.drv.log)
        return self.drv.log[self.marks[first]:end]

    # phases ------------------------------------------------------------------------------------------------
    def _connect(self) -> None:
        conn = self.sim.connect(source_system=GCS_SYSID, source_component=GCS_COMPID)
        self.drv = Driver(self.sim, conn)
        self.marks["connect"], self.times["connect"] = 0, 0.0
        self.drv.run_for(1.0)  # the recording asks for nothing during its first 3 s (of a 41 s start-up)

    def _requests(self) -> None:
        drv = self.drv
        assert drv is not None
        cursor = drv.mark()
        self.data["version_ack"] = drv.command(512, [148])
        self.data["autopilot_version"] = drv.wait("AUTOPILOT_VERSION", since=cursor, max_sim_s=2.0).msg
        self.data["interval_requests"] = []
        for req in ref_out(self.ref, "COMMAND_LONG"):
            if req["command"] == 511:
                ack = drv.command(511, [req["param1"], req["param2"]])
                self.data["interval_requests"].append((int(req["param1"]), req["param2"], ack))

    def _params(self) -> None:
        drv = self.drv
        assert drv is not None
        self.times["rates_from"] = drv.t_s
        drv.run_for(5.0)  # hovering: the requested streams' rates
        self.times["rates_to"] = drv.t_s
        self.data["read_guid"] = drv.param_read("GUID_TIMEOUT")
        self.data["read_posxy"] = drv.param_read("PSC_POSXY_P")
        cursor = drv.mark()
        drv.conn.mav.param_request_list_send(drv.conn.target_system, 1)
        first = drv.wait("PARAM_VALUE", lambda m: m.param_index != 65535, since=cursor, max_sim_s=5.0,
                         what="the first PARAM_VALUE of the list").msg
        count = int(first.param_count)
        drv.run_until(
            lambda: len({r.msg.param_index for r in drv.find("PARAM_VALUE", since=cursor)
                         if r.msg.param_index != 65535}) >= count,
            30.0, f"all {count} PARAM_VALUEs of PARAM_REQUEST_LIST",
        )
        drv.pump(0.3)
        self.data["param_list"] = [r.msg for r in drv.find("PARAM_VALUE", since=cursor)]

    def _guided_arm(self) -> None:
        drv = self.drv
        assert drv is not None
        self.data["guided_ack"] = drv.set_mode(GUIDED)
        self.data["arm_acks"] = drv.arm_when_ready(max_sim_s=90.0)  # once a (simulated) second, as recorded
        self.times["armed"] = drv.t_s

    def _takeoff(self) -> None:
        drv = self.drv
        assert drv is not None
        self.data["takeoff_ack"] = drv.command(22, [0, 0, 0, 0, 0, 0, 10])
        assert self.data["takeoff_ack"].result == MAV_RESULT_ACCEPTED, self.data["takeoff_ack"]
        drv.run_until(lambda: drv.landed_state() == LANDED_IN_AIR and (p := drv.position()) is not None
                      and -p.z > 9.5, 60.0, "take-off to 10 m complete (landed_state IN_AIR, 9.5 m up)")
        drv.run_for(3.0)

    def _local_target(self) -> None:
        drv = self.drv
        assert drv is not None
        drv.local_target(1, MASK_POSITION, pos=(20, 0, -10))
        self.times["local_target_sent"] = drv.t_s
        drv.run_until(lambda: (p := drv.position()) is not None and math.dist((p.x, p.y, p.z), (20, 0, -10)) < 0.5,
                      40.0, "reaching the LOCAL_NED target (20, 0, -10)")
        drv.wait_settled()
        drv.run_for(2.0)

    def _body_offset(self) -> None:
        drv = self.drv
        assert drv is not None
        start = drv.fresh_position()
        yaw = drv.last("ATTITUDE").yaw
        goal = (start.x + 5 * math.cos(yaw), start.y + 5 * math.sin(yaw), start.z)
        self.data["body_offset"] = (start, yaw, goal)
        drv.local_target(9, MASK_POSITION, pos=(5, 0, 0))
        drv.run_until(lambda: (p := drv.position()) is not None and math.dist((p.x, p.y, p.z), goal) < 0.5,
                      30.0, f"reaching the BODY_OFFSET_NED target 5 m ahead {goal}")
        drv.wait_settled()
        drv.run_for(2.0)

    def _velocity(self) -> None:
        drv = self.drv
        assert drv is not None
        drv.local_target(1, MASK_VELOCITY, vel=(2, 0, 0))
        self.times["velocity_sent"] = drv.t_s
        drv.run_for(10.0)

    def _unsupported_frame(self) -> None:
        drv = self.drv
        assert drv is not None
        drv.local_target(1, MASK_VELOCITY, vel=(2, 0, 0))  # moving again, so that a stop is observable
        drv.run_for(1.5)
        self.data["speed_before_bad_frame"] = speed_mps(drv.position())
        drv.local_target(2, MASK_POSITION, pos=(0, 0, -10))  # MAV_FRAME_MISSION: not a target frame
        self.times["bad_frame_sent"] = drv.t_s
        drv.run_for(6.0)

    def _unknown_command(self) -> None:
        drv = self.drv
        assert drv is not None
        self.data["unknown_ack"] = drv.command(31999)

    def _mission(self) -> None:
        drv = self.drv
        assert drv is not None
        home = drv.last("HOME_POSITION")
        assert home is not None, "no HOME_POSITION received by mission time (it was requested at 1 Hz)"
        rec_items = ref_out(self.ref, "MISSION_ITEM_INT")
        rec_home = rec_items[0]
        items = []
        for it in rec_items:
            dx, dy = it["x"] - rec_home["x"], it["y"] - rec_home["y"]
            if it["seq"] == 0:
                x, y = home.latitude, home.longitude
            else:
                x, y = home.latitude + dx, home.longitude + dy
            items.append(dict(it, x=int(x), y=int(y)))
        self.data["uploaded"] = items
        cursor = drv.mark()
        self.marks["mission_upload"] = cursor
        drv.conn.mav.mission_count_send(drv.conn.target_system, 1, len(items), 0)
        served = set()
        while True:
            r = drv.wait(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], since=drv.mark() if served
                         else cursor, max_sim_s=3.0, what="the vehicle's next mission upload request or ACK")
            if r.type == "MISSION_ACK":
                break
            it = items[r.msg.seq]
            drv.conn.mav.mission_item_int_send(
                drv.conn.target_system, 1, it["seq"], it["frame"], it["command"], it["current"],
                it["autocontinue"], it["param1"], it["param2"], it["param3"], it["param4"],
                it["x"], it["y"], it["z"], 0,
            )
            served.add(r.msg.seq)
            if len(served) > 3 * len(items):
                raise AssertionError("sim-bridge keeps requesting mission items (more than 3x the count)")
        drv.pump(0.2)
        self.marks["mission_download"] = drv.mark()
        cursor = drv.mark()
        drv.conn.mav.mission_request_list_send(drv.conn.target_system, 1, 0)
        count = drv.wait("MISSION_COUNT", since=cursor, max_sim_s=2.0, what="MISSION_COUNT").msg
        got = []
        for seq in range(count.count):
            drv.conn.mav.mission_request_int_send(drv.conn.target_system, 1, seq, 0)
            got.append(drv.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, max_sim_s=2.0,
                                what=f"MISSION_ITEM_INT seq {seq}").msg)
        drv.conn.mav.mission_ack_send(drv.conn.target_system, 1, 0, 0)
        drv.pump(0.1)
        self.data["download_count"] = count
        self.data["downloaded"] = got

    def _land(self) -> None:
        drv = self.drv
        assert drv is not None
        self.data["land_ack"] = drv.set_mode(LAND)
        self.times["land_sent"] = drv.t_s
        drv.run_until(lambda: not drv.armed(), 90.0, "LAND touching down and disarming")
        self.times["disarmed"] = drv.t_s
        drv.run_for(3.0)


@pytest.fixture(scope="module")
def session(reference):
    with SimBridge(lockstep=True, seed=1) as sim:
        yield Session(sim, reference)


def msgs(entries: list, mtype: str) -> list:
    return [e.msg for e in entries if e.type == mtype]


def vehicle_heartbeats(entries: list) -> list:
    return [e for e in entries if e.type == "HEARTBEAT" and e.msg.get_srcComponent() == 1]


# --- tests -------------------------------------------------------------------------------------------------
def test_reference_recording_is_present_and_complete(reference):
    types = {r["msg"]["mavpackettype"] for r in reference}
    assert {"HEARTBEAT", "COMMAND_ACK", "PARAM_VALUE", "MISSION_REQUEST", "POSITION_TARGET_LOCAL_NED"} <= types


def test_heartbeat_identity_and_rate(session, reference):
    drv = session.require("land")
    hbs = vehicle_heartbeats(drv.log)
    ref_hb = ref_in(reference, "HEARTBEAT")[0]
    for e in hbs:
        m = e.msg
        assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)
        assert (m.type, m.autopilot, m.mavlink_version) == (ref_hb["type"], ref_hb["autopilot"],
                                                            ref_hb["mavlink_version"]), m
    # 1 Hz in simulated time, as ArduPilot's 1 Hz heartbeat (117 in the recording's 113 s)
    rate = len(hbs) / drv.t_s
    assert 0.85 <= rate <= 1.15, f"{len(hbs)} HEARTBEATs in {drv.t_s:.1f} simulated s (expected ~1 Hz)"


def test_streams_are_off_until_requested(session, reference):
    session.require("connect")
    unrequested = Counter(e.type for e in session.between("connect", "requests"))
    assert session.between("connect", "requests"), "nothing at all received before the first request"
    # what ArduPilot sent before the first request: HEARTBEAT, STATUSTEXT, PARAM_VALUE (calibration saves)
    # and the event messages ArduPilot sends unasked: TIMESYNC every 10 s, GPS_GLOBAL_ORIGIN and HOME_POSITION
    # when the EKF origin / home are set (both at 19.92 s in the recording)
    allowed = {"HEARTBEAT", "STATUSTEXT", "PARAM_VALUE", "TIMESYNC", "GPS_GLOBAL_ORIGIN", "HOME_POSITION"}
    extra = {t: n for t, n in unrequested.items() if t not in allowed}
    assert not extra, f"sim-bridge streamed {extra} before any stream was requested (ArduPilot sends none)"


def test_autopilot_version_on_request_message(session, reference):
    session.require("requests")
    ack = session.data["version_ack"]
    assert ack.result == MAV_RESULT_ACCEPTED
    caps = session.data["autopilot_version"].capabilities
    ref_caps = ref_in(reference, "AUTOPILOT_VERSION")[0]["capabilities"]
    missing = [name for name, bit in MAV_PROTOCOL_CAPABILITY.items() if not caps & bit]
    assert not missing, f"AUTOPILOT_VERSION capabilities {caps:#x} lack {missing} (ArduPilot: {ref_caps:#x})"


def test_set_message_interval_is_acked_and_rates_match(session, reference):
    drv = session.require("requests")
    requests = session.data["interval_requests"]
    assert len(requests) == 8, requests
    for msg_id, _, ack in requests:
        assert ack.result == MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL({msg_id}) answered {ack.result}"
    t0, t1 = session.times["rates_from"] + 1.0, session.times["rates_to"]
    window = [e for e in drv.log if t0 < e.t_s <= t1]
    names = {30: "ATTITUDE", 33: "GLOBAL_POSITION_INT", 1: "SYS_STATUS", 245: "EXTENDED_SYS_STATE"}
    for msg_id, interval_us, _ in requests:
        if msg_id not in names:
            continue  # LOCAL_POSITION_NED / HOME_POSITION need the EKF origin, POSITION_TARGET_* need GUIDED
        expected_hz = 1e6 / interval_us
        n = sum(1 for e in window if e.type == names[msg_id])
        rate = n / (t1 - t0)
        assert abs(rate - expected_hz) <= 0.25 * expected_hz + 0.3, (
            f"{names[msg_id]} at {rate:.2f} Hz (simulated) after asking for {expected_hz:.1f} Hz")


def test_rates_in_flight_match_the_recording(session, reference):
    """Once flying in GUIDED, every requested message arrives at its requested rate, as in the recording."""
    drv = session.require("body_offset")
    t0, t1 = session.times["local_target_sent"], session.times["body_offset"]
    window = [e for e in drv.log if t0 < e.t_s <= t1]
    span = t1 - t0
    ref_rows = [r for r in reference if r["dir"] == "in" and 50 <= r["wall_s"] < 80]
    ref_rates = {t: n / 30.0 for t, n in Counter(r["msg"]["mavpackettype"] for r in ref_rows).items()}
    for mtype in ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYS_STATUS", "EXTENDED_SYS_STATE",
                  "HOME_POSITION", "POSITION_TARGET_LOCAL_NED", "HEARTBEAT"):
        rate = sum(1 for e in window if e.type == mtype) / span
        assert abs(rate - ref_rates[mtype]) <= 0.25 * ref_rates[mtype] + 0.3, (
            f"{mtype} at {rate:.2f} Hz simulated in flight; ArduPilot sent {ref_rates[mtype]:.2f} Hz")


def test_message_set_matches_the_recording(session, reference):
    drv = session.require("land")
    ours = {e.type for e in drv.log}
    theirs = {m["mavpackettype"] for m in ref_in(reference)}
    assert not theirs - ours, f"ArduPilot sent {sorted(theirs - ours)} in this session, sim-bridge never did"
    extra = {t: [round(e.t_s, 1) for e in drv.log if e.type == t][:5] for t in ours - theirs}
    phases = {name: round(t, 1) for name, t in session.times.items()}
    assert not extra, f"sim-bridge sent {extra} (type: first times), which ArduPilot did not; phases {phases}"


def test_command_acks_name_the_command_and_address_the_sender(session):
    drv = session.require("land")
    acks = msgs(drv.log, "COMMAND_ACK")
    assert acks
    for ack in acks:
        assert ack.get_srcComponent() == 1
        assert (ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID), ack


def test_command_ack_results_match_the_recording(session, reference):
    """Every command of the session, with its result, in order (repeats of the same pair collapsed)."""
    drv = session.require("land")
    ours = distinct_in_order([(m.command, m.result) for m in msgs(drv.log, "COMMAND_ACK")])
    theirs = distinct_in_order([(m["command"], m["result"]) for m in ref_in(reference, "COMMAND_ACK")])
    assert ours == theirs, f"(command, result) sequence {ours}, ArduPilot {theirs}"
    # exactly one ACK per command sent (clients retry on a missing ACK and mis-count on a doubled one)
    counts = Counter(m.command for m in msgs(drv.log, "COMMAND_ACK"))
    expected = {512: 1, 511: 8, 176: 2, 400: len(session.data["arm_acks"]), 22: 1, 31999: 1}
    assert dict(counts) == expected, f"ACKs per command {dict(counts)}, commands sent {expected}"


def test_param_read_replies(session, reference):
    session.require("params")
    ref = {m["param_id"]: m for m in ref_in(reference, "PARAM_VALUE") if m["param_index"] == 65535}
    for key, name in (("read_guid", "GUID_TIMEOUT"), ("read_posxy", "PSC_POSXY_P")):
        pv = session.data[key]
        assert pv.param_id == name
        assert pv.param_index == 65535, f"{name}: PARAM_REQUEST_READ answered with index {pv.param_index}"
        assert pv.param_type == ref[name]["param_type"], f"{name}: type {pv.param_type}"
        assert pv.param_count == session.data["param_list"][0].param_count
        listed = {m.param_id: m.param_value for m in session.data["param_list"]}
        assert pv.param_value == pytest.approx(listed[name]), f"{name}: read and list disagree"
    # GUID_TIMEOUT is protocol behaviour (3 s, as ArduPilot); gains such as PSC_POSXY_P are the simulator's tuning
    assert session.data["read_guid"].param_value == pytest.approx(ref["GUID_TIMEOUT"]["param_value"])


def test_param_list_indexing(session, reference):
    session.require("params")
    listed = [m for m in session.data["param_list"] if m.param_index != 65535]
    count = listed[0].param_count
    assert all(m.param_count == count for m in session.data["param_list"]), "param_count changes between replies"
    indexes = Counter(m.param_index for m in listed)
    assert sorted(indexes) == list(range(count)), (
        f"indexes are not 0..{count - 1}: missing {sorted(set(range(count)) - set(indexes))[:10]}, "
        f"extra {sorted(set(indexes) - set(range(count)))[:10]}")
    by_index: dict[int, str] = {}
    for m in listed:
        assert by_index.setdefault(m.param_index, m.param_id) == m.param_id, f"index {m.param_index} names two params"
    assert len(set(by_index.values())) == count, "a parameter name appears under two indexes"


def test_params_exist_with_ardupilot_types_and_defaults(session, reference):
    session.require("params")
    ours = {m.param_id: m for m in session.data["param_list"]}
    theirs = {m["param_id"]: m for m in ref_in(reference, "PARAM_VALUE")}
    needed = ["GUID_TIMEOUT", "DISARM_DELAY", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "SYSID_MYGCS", "PSC_POSXY_P",
              "PSC_VELXY_P", "PSC_VELXY_I", "PSC_VELXY_D", "ATC_ANG_RLL_P", "ATC_RAT_RLL_P", "ANGLE_MAX",
              "WPNAV_SPEED", "WPNAV_ACCEL", "SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"]
    missing = [n for n in needed if n not in ours]
    assert not missing, f"parameters missing from PARAM_REQUEST_LIST: {missing}"
    wrong_type = {n: (ours[n].param_type, theirs[n]["param_type"]) for n in ours.keys() & theirs.keys()
                  if ours[n].param_type != theirs[n]["param_type"]}
    assert not wrong_type, f"param_type (ours, ArduPilot's) differs: {wrong_type}"
    for name in ("GUID_TIMEOUT", "DISARM_DELAY", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "SYSID_MYGCS"):
        assert ours[name].param_value == pytest.approx(theirs[name]["param_value"]), (
            f"{name} default {ours[name].param_value}, ArduPilot {theirs[name]['param_value']}")


def test_heartbeat_fields_per_mode_and_arming_state(session, reference):
    drv = session.require("land")
    ref_states = distinct_in_order([(m["custom_mode"], m["base_mode"]) for m in ref_in(reference, "HEARTBEAT")])
    our_states = distinct_in_order([(e.msg.custom_mode, e.msg.base_mode) for e in vehicle_heartbeats(drv.log)])
    assert our_states == ref_states, (
        f"(custom_mode, base_mode) sequence {our_states}, ArduPilot {ref_states} "
        "(STABILIZE 0x51 → GUIDED 0x59 → armed 0xD9 → LAND armed 0xD1 → disarmed 0x51)")


def test_system_status_standby_on_ground_active_in_flight(session):
    drv = session.require("land")
    last_landed = None
    problems = []
    for e in drv.log[drv.log.index(vehicle_heartbeats(drv.log)[1]):]:
        if e.type == "EXTENDED_SYS_STATE":
            last_landed = e.msg.landed_state
        elif e.type == "HEARTBEAT" and e.msg.get_srcComponent() == 1:
            armed = bool(e.msg.base_mode & SAFETY_ARMED)
            if not armed and e.msg.system_status != 3:
                problems.append(f"t={e.t_s:.1f} disarmed but system_status {e.msg.system_status}")
            if last_landed == LANDED_IN_AIR and e.msg.system_status != 4:
                problems.append(f"t={e.t_s:.1f} in the air but system_status {e.msg.system_status}")
    assert not problems, problems[:5]


def test_arming_refused_until_position_estimate(session, reference):
    session.require("guided_arm")
    acks = session.data["arm_acks"]
    assert session.data["guided_ack"].result == MAV_RESULT_ACCEPTED
    assert len(acks) >= 2, "arming was accepted at once: ArduPilot refuses until the EKF has a position estimate"
    assert all(a.result == MAV_RESULT_FAILED for a in acks[:-1]), [a.result for a in acks]
    assert acks[-1].result == MAV_RESULT_ACCEPTED
    arm_phase = session.between("guided_arm", "takeoff")
    refusals = [(e.t_s, e.msg.severity, e.msg.text) for e in arm_phase if e.type == "STATUSTEXT"
                and e.msg.text.startswith("Arm: ")]
    ref_texts = {(m["severity"], m["text"]) for m in ref_in(reference, "STATUSTEXT") if m["text"].startswith("Arm:")}
    assert (2, "Arm: Need Position Estimate") in ref_texts
    assert any((sev, text) == (2, "Arm: Need Position Estimate") for _, sev, text in refusals), (
        f"no CRITICAL 'Arm: Need Position Estimate' among the refusal texts {refusals[:4]}")
    assert len({round(t, 3) for t, _, _ in refusals}) >= len(acks) - 1, "a refusal came without a STATUSTEXT reason"
    assert all(sev == 2 for _, sev, _ in refusals), refusals[:4]


def test_position_estimate_appears_in_the_order_ardupilot_reports_it(session, reference):
    drv = session.require("guided_arm")
    first = {}
    for e in drv.log:
        first.setdefault(e.type, e.t_s)
    armed_t = session.times["armed"]
    for mtype in ("GPS_GLOBAL_ORIGIN", "HOME_POSITION", "LOCAL_POSITION_NED"):
        assert mtype in first and first[mtype] <= armed_t, f"{mtype} not received before arming was accepted"
    assert first["HOME_POSITION"] >= first["GPS_GLOBAL_ORIGIN"] - 1e-6, "HOME_POSITION before the EKF origin"
    # recording: origin set at 19.9 s, LOCAL_POSITION_NED only from 41.5 s ("EKF3 IMU0 is using GPS"), while
    # arming said "Need Position Estimate" in between: no local position while there is no position estimate
    no_estimate = [e.t_s for e in session.between("guided_arm", "takeoff") if e.type == "STATUSTEXT"
                   and e.msg.text == "Arm: Need Position Estimate"]
    assert no_estimate, "no 'Arm: Need Position Estimate' refusal to compare with"
    assert first["LOCAL_POSITION_NED"] > no_estimate[-1], (
        f"LOCAL_POSITION_NED from t={first['LOCAL_POSITION_NED']:.1f} s, but arming still refused with "
        f"'Need Position Estimate' at t={no_estimate[-1]:.1f} s")


def test_statustext_wording_and_severity(session, reference):
    drv = session.require("land")
    ours = {(sev, text) for _, sev, text in drv.texts()}
    for wanted in ((6, "Arming motors"), (6, "Disarming motors"), (6, "Flight plan received")):
        assert wanted in {(m["severity"], m["text"]) for m in ref_in(reference, "STATUSTEXT")}
        assert wanted in ours, f"STATUSTEXT {wanted} (severity, text) as ArduPilot sends it is missing"
    # every text both send carries ArduPilot's severity
    theirs = {m["text"]: m["severity"] for m in ref_in(reference, "STATUSTEXT")}
    wrong = {text: (sev, theirs[text]) for sev, text in ours if text in theirs and sev != theirs[text]}
    assert not wrong, f"STATUSTEXT severities (ours, ArduPilot's) differ: {wrong}"
    common = {text for _, text in ours} & set(theirs)
    assert len(common) >= 5, f"only {sorted(common)} of ArduPilot's texts appear"


def test_takeoff_and_landing_landed_states(session, reference):
    drv = session.require("land")
    assert session.data["takeoff_ack"].result == MAV_RESULT_ACCEPTED
    ref_seq = distinct_in_order([m["landed_state"] for m in ref_in(reference, "EXTENDED_SYS_STATE")])
    assert ref_seq == [LANDED_ON_GROUND, LANDED_TAKEOFF, LANDED_IN_AIR, LANDED_LANDING, LANDED_ON_GROUND]
    ours = msgs(drv.log, "EXTENDED_SYS_STATE")
    assert distinct_in_order([m.landed_state for m in ours]) == ref_seq
    assert {m.vtol_state for m in ours} == {m["vtol_state"] for m in ref_in(reference, "EXTENDED_SYS_STATE")}


def test_position_target_local_ned_only_in_guided(session):
    drv = session.require("land")
    before = msgs(session.between("connect", "guided_arm"), "POSITION_TARGET_LOCAL_NED")
    after_land = [e for e in session.between("land") if e.type == "POSITION_TARGET_LOCAL_NED"
                  and e.t_s > session.times["land_sent"] + 0.5]
    assert not before, "POSITION_TARGET_LOCAL_NED sent outside GUIDED (before the mode change)"
    assert not after_land, "POSITION_TARGET_LOCAL_NED still sent after switching to LAND"
    assert all(m.coordinate_frame == 1 for m in msgs(drv.log, "POSITION_TARGET_LOCAL_NED"))


def test_position_target_local_ned_reports_the_submode(session, reference):
    session.require("velocity")
    # recording: takeoff and position targets report 0x0DF8; velocity targets 0x0C07
    ref_masks = {m["type_mask"] for m in ref_in(reference, "POSITION_TARGET_LOCAL_NED")}
    assert {MASK_POSITION, 0x0C07} <= ref_masks
    lt = [e.msg for e in session.between("local_target", "body_offset") if e.type == "POSITION_TARGET_LOCAL_NED"]
    assert lt and lt[-1].type_mask == MASK_POSITION
    assert (lt[-1].x, lt[-1].y, lt[-1].z) == pytest.approx((20, 0, -10), abs=1e-3)
    _, _, goal = session.data["body_offset"]
    bo = [e.msg for e in session.between("body_offset", "velocity") if e.type == "POSITION_TARGET_LOCAL_NED"]
    assert bo and bo[-1].type_mask == MASK_POSITION
    assert (bo[-1].x, bo[-1].y, bo[-1].z) == pytest.approx(goal, abs=0.3), "BODY_OFFSET_NED target not 5 m ahead"
    vel = [e.msg for e in session.between("velocity", "unsupported_frame") if e.type == "POSITION_TARGET_LOCAL_NED"]
    assert vel and vel[0].type_mask & 0x7 == 0x7 and not vel[0].type_mask & 0x38, (
        f"velocity submode reported with type_mask {vel[0].type_mask:#06x} (ArduPilot: 0x0c07)")
    assert vel[0].vx == pytest.approx(2.0, abs=1e-3)


def test_position_target_global_int_follows_the_target(session, reference):
    session.require("local_target")
    drv = session.drv
    home = drv.last("HOME_POSITION")
    ptg = [e.msg for e in session.between("local_target", "body_offset") if e.type == "POSITION_TARGET_GLOBAL_INT"]
    ref_frames = {m["coordinate_frame"] for m in ref_in(reference, "POSITION_TARGET_GLOBAL_INT")}
    assert ptg, "no POSITION_TARGET_GLOBAL_INT while flying to a position target (requested at 2 Hz)"
    last = ptg[-1]
    assert last.coordinate_frame in ref_frames, f"frame {last.coordinate_frame}, ArduPilot {ref_frames}"
    assert last.type_mask & 0x7 == 0
    north_m = (last.lat_int - home.latitude) * 1e-7 * 111_320
    assert north_m == pytest.approx(20, abs=1.0), "POSITION_TARGET_GLOBAL_INT lat is not 20 m north of home"
    assert last.alt == pytest.approx(home.altitude / 1000 + 10, abs=1.0), "target altitude not AMSL home + 10 m"


def test_velocity_target_ends_after_guid_timeout(session):
    session.require("velocity")
    t_sent = session.times["velocity_sent"]
    entries = session.between("velocity", "unsupported_frame")
    moving = [e.t_s for e in entries if e.type == "POSITION_TARGET_LOCAL_NED" and abs(e.msg.vx - 2) < 1e-3]
    stopped = [e.t_s for e in entries if e.type == "POSITION_TARGET_LOCAL_NED" and abs(e.msg.vx) < 1e-3
               and e.t_s > t_sent]
    assert moving and stopped, "the velocity target never showed, or never ended"
    timeout_s = stopped[0] - t_sent
    assert 2.5 <= timeout_s <= 3.6, f"velocity target ended after {timeout_s:.2f} s (GUID_TIMEOUT 3 s)"
    speeds = [(e.t_s, speed_mps(e.msg)) for e in entries if e.type == "LOCAL_POSITION_NED"]
    assert max(s for _, s in speeds) > 1.5, "the vehicle never approached the 2 m/s velocity target"
    late = [s for t, s in speeds if t > stopped[0] + 5.0]
    assert late and max(late) < 0.3, f"still moving {max(late or [99]):.2f} m/s 5 s after the target timed out"


def test_unsupported_frame_stops_the_vehicle(session):
    session.require("unsupported_frame")
    assert session.data["speed_before_bad_frame"] > 1.0, "the vehicle was not moving before the bad frame"
    t_bad = session.times["bad_frame_sent"]
    entries = session.between("unsupported_frame", "unknown_command")
    targets = [e for e in entries if e.type == "POSITION_TARGET_LOCAL_NED" and e.t_s > t_bad + 0.3]
    assert targets, "no POSITION_TARGET_LOCAL_NED after the unsupported frame"
    assert all(math.hypot(e.msg.vx, e.msg.vy) < 1e-3 for e in targets if e.msg.type_mask & 0x7 == 0x7), (
        "velocity target still non-zero after a target in an unsupported frame (ArduPilot stops: init(true))")
    speeds = [speed_mps(e.msg) for e in entries if e.type == "LOCAL_POSITION_NED" and e.t_s > t_bad + 4.0]
    assert speeds and max(speeds) < 0.3, f"still moving {max(speeds or [99]):.2f} m/s 4 s after the bad frame"


def test_unknown_command_is_unsupported(session, reference):
    session.require("unknown_command")
    ref_ack = [m for m in ref_in(reference, "COMMAND_ACK") if m["command"] == 31999][0]
    assert ref_ack["result"] == MAV_RESULT_UNSUPPORTED
    assert session.data["unknown_ack"].result == MAV_RESULT_UNSUPPORTED


def test_mission_upload_asks_with_mission_request(session, reference):
    session.require("mission")
    entries = session.drv.log[session.marks["mission_upload"]:session.marks["mission_download"]]
    requests = [e.msg for e in entries if e.type in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
    assert [m.get_type() for m in requests] == ["MISSION_REQUEST"] * 5, (
        f"upload requests {[m.get_type() for m in requests]}: ArduPilot asks with MISSION_REQUEST (id "
        f"{MISSION_REQUEST_ID}), not MISSION_REQUEST_INT")
    assert [m.seq for m in requests] == [m["seq"] for m in ref_in(reference, "MISSION_REQUEST")]
    assert all((m.target_system, m.target_component) == (GCS_SYSID, GCS_COMPID) for m in requests)
    acks = [e.msg for e in entries if e.type == "MISSION_ACK"]
    assert len(acks) == 1 and acks[0].type == 0, acks


def test_mission_download_sequence_and_frames(session, reference):
    session.require("mission")
    count = session.data["download_count"]
    assert count.count == 5
    got, sent = session.data["downloaded"], session.data["uploaded"]
    ref_items = ref_in(reference, "MISSION_ITEM_INT")
    frame_back = {m_out["seq"]: m_in["frame"] for m_out, m_in in zip(ref_out(reference, "MISSION_ITEM_INT"),
                                                                     ref_items, strict=True)}
    home = session.drv.last("HOME_POSITION")
    for item, up in zip(got, sent, strict=True):
        assert item.seq == up["seq"]
        assert item.command == up["command"]
        assert item.frame == frame_back[item.seq], f"seq {item.seq}: frame {item.frame}, ArduPilot {frame_back}"
        if item.seq == 0:
            assert item.z == pytest.approx(home.altitude / 1000, abs=0.5), "seq 0 (home) z must be AMSL"
        else:
            assert (item.x, item.y, item.z) == (up["x"], up["y"], pytest.approx(up["z"]))


def test_land_descends_and_disarms(session, reference):
    drv = session.require("land")
    assert session.data["land_ack"].result == MAV_RESULT_ACCEPTED
    duration = session.times["disarmed"] - session.times["land_sent"]
    assert duration < 60, f"LAND took {duration:.0f} simulated s to disarm"
    last_hb = vehicle_heartbeats(drv.log)[-1].msg
    assert (last_hb.custom_mode, last_hb.base_mode, last_hb.system_status) == (LAND, 0x51, 3)
    assert drv.landed_state() == LANDED_ON_GROUND
