"""sim-bridge as a whole: a real process flown only through MAVLink over loopback.

- a 60 s (simulated) square flight at --speedup 20 under 5 N of wind: take-off, four corners, LAND, disarm;
  the outcome is asserted, the wall time only printed (the endpoint benchmark measures speed);
- lock-step runs are bit-identical across two runs with the same seed (the full received byte stream is
  compared), and differ with another seed (so the comparison can fail).
"""

from __future__ import annotations

import math
import time
from typing import Any

from tests.simproc import SimBridge, advance, command_long, recv_match_deadline, send_gcs_heartbeat

GUIDED, LAND = 4, 9
MASK_POSITION = 0x0DF8
ARMED = 0x80
LOCAL_POSITION_NED, ATTITUDE, HEARTBEAT, EXTENDED_SYS_STATE = 32, 30, 0, 245


def set_interval(conn: Any, msg_id: int, hz: float) -> None:
    ack = command_long(conn, 511, [msg_id, 1e6 / hz])
    assert ack.result == 0, f"SET_MESSAGE_INTERVAL {msg_id} answered {ack.result}"


class Telemetry:
    """Latest LOCAL_POSITION_NED / ATTITUDE / HEARTBEAT from a real-time connection."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.pos: Any = None
        self.att: list[Any] = []
        self.hb: Any = None
        self.texts: list[str] = []

    def pump(self, wall_s: float) -> None:
        deadline = time.monotonic() + wall_s
        while True:
            msg = self.conn.recv_match(blocking=True, timeout=max(deadline - time.monotonic(), 0.0))
            if msg is None:
                return
            kind = msg.get_type()
            if kind == "LOCAL_POSITION_NED":
                self.pos = msg
            elif kind == "ATTITUDE":
                self.att.append(msg)
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.hb = msg
            elif kind == "STATUSTEXT":
                self.texts.append(msg.text)
            if time.monotonic() >= deadline:
                return

    def until(self, predicate: Any, wall_s: float, what: str, gcs_heartbeat: bool = True) -> None:
        deadline = time.monotonic() + wall_s
        next_hb = 0.0
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {wall_s} wall s waiting for {what}; last position {self.pos}")
            if gcs_heartbeat and time.monotonic() >= next_hb:
                send_gcs_heartbeat(self.conn)
                next_hb = time.monotonic() + 0.05  # 1 Hz simulated at 20x
            self.pump(0.02)


def test_square_flight_in_5n_wind_at_speedup_20() -> None:
    wall_start = time.monotonic()
    with SimBridge(speedup=20, wind="5@90", seed=4) as sim:
        conn = sim.connect()
        tel = Telemetry(conn)
        for msg_id, hz in ((LOCAL_POSITION_NED, 10), (ATTITUDE, 10), (EXTENDED_SYS_STATE, 2)):
            set_interval(conn, msg_id, hz)
        assert command_long(conn, 176, [1, GUIDED]).result == 0
        tel.until(lambda: tel.pos is not None, 10.0, "LOCAL_POSITION_NED (position estimate)")
        assert command_long(conn, 400, [1]).result == 0, "arming refused with a position estimate"
        assert command_long(conn, 22, [0, 0, 0, 0, 0, 0, 10]).result == 0
        tel.until(lambda: tel.pos.z < -9.5, 10.0, "take-off to 10 m")
        t_boot0 = tel.pos.time_boot_ms
        corners = [(10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 0.0)]
        worst_hold_m = 0.0
        for north, east in corners:
            conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, MASK_POSITION, north, east, -10.0,
                                                        0, 0, 0, 0, 0, 0, 0, 0)
            tel.until(lambda n=north, e=east: math.hypot(tel.pos.x - n, tel.pos.y - e) < 0.3
                      and math.hypot(tel.pos.vx, tel.pos.vy) < 0.2, 10.0, f"corner ({north}, {east})")
            worst_hold_m = max(worst_hold_m, abs(tel.pos.z + 10.0))
        # holding the last corner against the wind (from the east, pushing west): the vehicle leans east
        tel.att.clear()
        tel.pump(0.3)
        mean_roll = sum(a.roll for a in tel.att) / max(len(tel.att), 1)
        assert mean_roll > 0.01, f"no lean into the 5 N east wind while holding position: roll {mean_roll:.3f} rad"
        assert command_long(conn, 176, [1, LAND]).result == 0
        tel.until(lambda: tel.hb is not None and not tel.hb.base_mode & ARMED, 10.0, "LAND touching down and disarming")
        flight_sim_s = (tel.pos.time_boot_ms - t_boot0) / 1000.0
        assert abs(tel.pos.x) < 1.0 and abs(tel.pos.y) < 1.0, f"landed at ({tel.pos.x:.2f}, {tel.pos.y:.2f})"
        assert tel.pos.z > -0.3, f"disarmed at {-tel.pos.z:.2f} m up"
        assert worst_hold_m < 1.0, f"altitude off by {worst_hold_m:.2f} m at a corner"
        assert "Disarming motors" in tel.texts
    wall_s = time.monotonic() - wall_start
    print(f"\nsquare flight: {flight_sim_s:.1f} simulated s after take-off, {wall_s:.2f} s wall for the whole test "
          f"(process start to clean stop) at --speedup 20")


def scripted_lockstep_session(seed: int) -> list[bytes]:
    """One scripted lock-step session: every byte the vehicle sent, in order."""
    received: list[bytes] = []
    with SimBridge("--gusts", "0.8", lockstep=True, seed=seed, wind="3@45") as sim:
        conn = sim.connect(send_heartbeat=False)

        def step(sim_s: float) -> None:
            for msg in advance(conn, sim_s):
                received.append(bytes(msg.get_msgbuf()))

        def command(cmd: int, params: list[float]) -> None:
            conn.mav.command_long_send(1, 1, cmd, 0, *(params + [0.0] * (7 - len(params))))
            ack = recv_match_deadline(conn, "COMMAND_ACK", 5.0, condition=lambda m: m.command == cmd)
            received.append(bytes(ack.get_msgbuf()))

        for msg_id, hz in ((LOCAL_POSITION_NED, 50), (ATTITUDE, 50), (33, 10), (1, 1), (193, 2), (2, 1)):
            command(511, [msg_id, 1e6 / hz])
        command(176, [1, GUIDED])
        step(3.0)
        command(400, [1])
        command(22, [0, 0, 0, 0, 0, 0, 8])
        step(8.0)
        for i in range(40):  # a policy-like stream of setpoints at 10 Hz
            conn.mav.set_position_target_local_ned_send(0, 1, 1, 1, MASK_POSITION, 0.1 * i, 0.05 * i, -8.0,
                                                        0, 0, 0, 0, 0, 0, 0, 0)
            step(0.1)
        step(5.0)
    return received


def test_lockstep_runs_are_bit_identical_with_the_same_seed() -> None:
    first = scripted_lockstep_session(seed=11)
    second = scripted_lockstep_session(seed=11)
    other = scripted_lockstep_session(seed=12)
    assert len(first) > 1500, f"only {len(first)} messages in the session"
    assert first == second, next(f"message {i} differs: {a!r} vs {b!r}" for i, (a, b) in
                                 enumerate(zip(first, second, strict=False)) if a != b) if len(first) == len(
        second) else f"{len(first)} vs {len(second)} messages"
    assert first != other, "a different seed (gusts on) gave the same telemetry: the comparison cannot fail"
