"""COMMAND_LONG / COMMAND_INT: one shape (``Command``), one table (``COMMANDS``), one function per command.

Each handler takes the server, the link, the message and the command and returns the MAV_RESULT for the ACK;
a reply that must follow the ACK goes in ``srv.after_ack``. ArduPilot's GCS_MAVLINK*::handle_command_* checks.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.endpoint import arming, boot, lockstep_reboot, navigation, telemetry
from sim_bridge.endpoint.arming import FORCE_ARM_MAGIC, FORCE_DISARM_MAGIC
from sim_bridge.endpoint.copter import ACCEPTED, DENIED, FAILED, SEV_INFO, UNSUPPORTED, Mode
from sim_bridge.endpoint.lockstep_reboot import MAV_CMD_USER_1
from sim_bridge.endpoint.timeloop import HEARTBEAT_PERIOD_S

if TYPE_CHECKING:
    from sim_bridge.endpoint.links import LinkState
    from sim_bridge.endpoint.server import Server

log = logging.getLogger("sim_bridge.endpoint")

SCHED_LOOP_PERIOD_US = 2500  # ArduCopter's main loop, SCHED_LOOP_RATE 400 Hz (caps message rates at 320 Hz)

# location-bearing commands whose COMMAND_LONG form carries degrees in param5/6 (relative altitude)
_LOCATION_COMMANDS = frozenset({mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_NAV_TAKEOFF,
                                mavlink.MAV_CMD_DO_SET_HOME})


@dataclass
class Command:
    """A COMMAND_LONG or COMMAND_INT in one shape (x/y as degrees * 1e7 when the command has a location)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int
    is_int: bool

    @property
    def p(self) -> tuple[float, ...]:
        """Shorthand: ``cmd.p[0]`` is param1."""
        return self.params


def on_command_long(srv: Server, ls: LinkState, msg: Any) -> None:
    p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    if msg.command in _LOCATION_COMMANDS:
        # degrees in param5/6 -> degE7 as COMMAND_INT carries them; altitude relative to home
        lat = p[4] * 1e7 if math.isfinite(p[4]) else p[4]
        lon = p[5] * 1e7 if math.isfinite(p[5]) else p[5]
        p = (p[0], p[1], p[2], p[3], lat, lon, p[6])
    run_command(srv, ls, msg, Command(msg.command, p, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, False))


def on_command_int(srv: Server, ls: LinkState, msg: Any) -> None:
    p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
    run_command(srv, ls, msg, Command(msg.command, p, msg.frame, True))


def run_command(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> None:
    handler = COMMANDS.get(cmd.command)
    if handler is None:
        log.info("command %d from sysid %d not supported", cmd.command, msg.get_srcSystem())
        srv.ack(ls, msg, cmd.command, UNSUPPORTED)
        return
    if cmd.command == MAV_CMD_USER_1:
        lockstep_reboot.cmd_lockstep(srv, ls, msg, cmd)  # acks itself, after simulating
        return
    result = handler(srv, ls, msg, cmd)
    srv.ack(ls, msg, cmd.command, result)
    post = srv.after_ack
    if post is not None:
        srv.after_ack = None
        post()


def arm_disarm(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    p1, p2 = cmd.p[0], cmd.p[1]
    if p1 == 1.0:
        return srv.vehicle.arm(force=p2 == FORCE_ARM_MAGIC)
    if p1 == 0.0:
        return srv.vehicle.disarm(force=p2 == FORCE_DISARM_MAGIC)
    return UNSUPPORTED


def flight_termination(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    if not cmd.p[0] > 0.5:
        return FAILED
    log.warning("flight termination commanded by sysid %d: motors stopped", msg.get_srcSystem())
    arming.terminate(srv.vehicle)
    return ACCEPTED


def set_mode(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    if not math.isfinite(cmd.p[0]) or not math.isfinite(cmd.p[1]):
        return DENIED
    if int(cmd.p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        ok = srv.vehicle.set_mode(int(cmd.p[1]), f"DO_SET_MODE from sysid {msg.get_srcSystem()}")
        return ACCEPTED if ok else FAILED
    return DENIED


def takeoff(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    # GCS_MAVLINK_Copter::handle_MAV_CMD_NAV_TAKEOFF: DENIED unless the frame is exactly
    # MAV_FRAME_GLOBAL_RELATIVE_ALT (3), not even its _INT twin (6); COMMAND_LONG is given frame 3
    # (mav_frame_for_command_long)
    if cmd.is_int and cmd.frame != mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT:
        return DENIED
    return srv.vehicle.takeoff(float(cmd.p[6]))


def land(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    return srv.vehicle.land_command()


def rtl(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    return ACCEPTED if srv.vehicle.set_mode(Mode.RTL) else FAILED


def loiter_unlim(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    return ACCEPTED if srv.vehicle.set_mode(Mode.LOITER) else FAILED


def condition_yaw(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    return srv.vehicle.condition_yaw(cmd.p[0], cmd.p[1], cmd.p[2], cmd.p[3])


def reposition(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    flags = int(cmd.p[1]) if math.isfinite(cmd.p[1]) else 0
    change_mode = bool(flags & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
    lat, lon = cmd.p[4], cmd.p[5]
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return DENIED
    # param4 (yaw) is ignored
    return navigation.reposition(srv.vehicle, lat, lon, float(cmd.p[6]), cmd.frame, change_mode)


def set_home(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    if cmd.p[0] == 1.0:
        return boot.set_home(srv.vehicle, True)
    if cmd.frame not in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT) and cmd.is_int:
        return DENIED
    lat, lon, alt = cmd.p[4], cmd.p[5], cmd.p[6]
    if not all(math.isfinite(v) for v in (lat, lon, alt)):
        return DENIED
    return boot.set_home(srv.vehicle, False, lat, lon, alt)


def mission_start(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    """GCS_MAVLINK_Copter::handle_MAV_CMD_MISSION_START: first/last item (param1/2) other than 0 → DENIED;
    then set_mode(AUTO), which is allowed disarmed as for DO_SET_MODE (ModeAuto::init's checks run only
    when armed) → ACCEPTED and the mission starts unless already running; a refused mode change → FAILED."""
    if cmd.p[0] != 0.0 or cmd.p[1] != 0.0:
        return DENIED
    if not srv.vehicle.set_mode(Mode.AUTO, f"MISSION_START from sysid {msg.get_srcSystem()}"):
        return FAILED
    if not srv.vehicle.mission.active:
        srv.vehicle.mission.start()
    return ACCEPTED


def change_speed(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    """GCS_MAVLINK_Copter::handle_MAV_CMD_DO_CHANGE_SPEED: param2 (m/s) not > 0 → DENIED (Copter gives -1
    and -2 no "keep"/"default" meaning: they are refused too); param1 SPEED_TYPE 0/1 horizontal, 2 climb,
    3 descent, 4 (ENUM_END) DENIED, any other FAILED; then the mode's set_speed_*_cms (FAILED where the mode
    has none)."""
    speed = cmd.p[1]
    if not (math.isfinite(speed) and speed > 0.0):
        return DENIED
    if not math.isfinite(cmd.p[0]):
        return FAILED
    speed_type = int(cmd.p[0])
    if speed_type == mavlink.SPEED_TYPE_ENUM_END:
        return DENIED
    if speed_type not in (0, 1, 2, 3):
        return FAILED
    return navigation.change_speed(srv.vehicle, speed_type, float(speed))


def pause_continue(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    """GCS_MAVLINK_Copter::handle_command_pause_continue: (uint8_t)param1 0 pause, 1 resume, else DENIED;
    a mode that cannot → "Failed to pause" / "Failed to resume" and FAILED."""
    p1 = cmd.p[0]
    action = int(p1) & 0xFF if math.isfinite(p1) and 0 <= p1 < 256 else -1
    if action == 0:
        if navigation.pause(srv.vehicle):
            return ACCEPTED
        ls.channel.send(mavlink.MAVLink_statustext_message(SEV_INFO, b"Failed to pause", 0, 0))
        return FAILED
    if action == 1:
        if navigation.resume(srv.vehicle):
            return ACCEPTED
        ls.channel.send(mavlink.MAVLink_statustext_message(SEV_INFO, b"Failed to resume", 0, 0))
        return FAILED
    return DENIED


def set_mission_current(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    if not math.isfinite(cmd.p[0]):
        return DENIED
    return ACCEPTED if srv.vehicle.mission.set_current(int(cmd.p[0])) else FAILED


def set_message_interval(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    """GCS_MAVLINK::handle_command_set_message_interval / set_message_interval (GCS_Common.cpp).

    param3 (response target) non-zero → DENIED; an id with no ap_message → DENIED with SITL's STATUSTEXT;
    interval (int32 µs): 0 → the default rate (no stream has one here: off), -1 → off, other negative →
    DENIED, < 1000 → 1 ms, > 60 s → 60 s, else whole milliseconds; a rate above 0.8 × SCHED_LOOP_RATE
    (400 Hz: intervals of 2 ms and less) → DENIED with "Requested rate ... too fast"."""
    msg_id, interval_f = cmd.p[0], cmd.p[1]
    if not (math.isfinite(msg_id) and math.isfinite(interval_f)):
        return DENIED
    if cmd.p[2] != 0.0:
        return DENIED
    msg_id = int(msg_id)
    if msg_id not in telemetry.BUILDERS or msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        srv.statustext(SEV_INFO, f"No ap_message for mavlink id ({msg_id})")
        return DENIED
    interval_us = int(max(min(interval_f, 2**31 - 1), -(2**31)))  # C's (int32_t) cast, saturated
    if interval_us == 0 or interval_us == -1:
        srv.set_interval(ls, msg_id, None)
        return ACCEPTED
    if interval_us < 0:
        return DENIED
    if interval_us < 1000:
        interval_ms = 1
    elif interval_us > 60_000_000:
        interval_ms = 60_000
    else:
        interval_ms = interval_us // 1000
    # GCS_MAVLINK::cap_message_interval raises a too-short interval to loop period / 800 (as a uint16, so
    # 3 ms at 400 Hz); set_message_interval refuses a request the cap would lengthen: 3 ms passes, 2 ms not
    capped_ms = int(SCHED_LOOP_PERIOD_US / 800.0) if interval_ms * 800 < SCHED_LOOP_PERIOD_US else interval_ms
    if capped_ms > interval_ms:
        srv.statustext(SEV_INFO, f"Requested rate for message ID {msg_id} too fast. Increase SCHED_LOOP_RATE")
        return DENIED
    srv.set_interval(ls, msg_id, interval_ms * 1e-3)
    return ACCEPTED


def get_message_interval(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
    if msg_id not in telemetry.BUILDERS:
        return DENIED
    if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
        interval_us = int(HEARTBEAT_PERIOD_S * 1e6)
    else:
        stream = ls.streams.get(msg_id)
        interval_us = -1 if stream is None else int(round(stream.interval_s * 1e6))
    srv.after_ack = lambda: ls.channel.send(mavlink.MAVLink_message_interval_message(msg_id, interval_us))
    return ACCEPTED


def request_message(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    msg_id = int(cmd.p[0]) if math.isfinite(cmd.p[0]) else -1
    builder = telemetry.BUILDERS.get(msg_id)
    if builder is None:
        return FAILED
    built = builder(srv.vehicle)
    if built is not None:
        srv.after_ack = lambda: ls.channel.send(built)
    return ACCEPTED


def get_home_position(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    """MAV_CMD_GET_HOME_POSITION (410, deprecated but still sent by MAVProxy every few seconds while it has
    no home): GCS_MAVLINK::handle_command_get_home_position sends HOME_POSITION and GPS_GLOBAL_ORIGIN,
    then the ACK says ACCEPTED; FAILED while home is not set."""
    home, origin = telemetry.home_position(srv.vehicle), telemetry.gps_global_origin(srv.vehicle)
    if home is None:
        return FAILED
    ls.channel.send(home)
    if origin is not None:
        ls.channel.send(origin)
    return ACCEPTED


def autopilot_capabilities(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    built = telemetry.autopilot_version(srv.vehicle)
    srv.after_ack = lambda: ls.channel.send(built)
    return ACCEPTED


COMMANDS = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    mavlink.MAV_CMD_DO_SET_MODE: set_mode,
    mavlink.MAV_CMD_DO_FLIGHTTERMINATION: flight_termination,
    mavlink.MAV_CMD_NAV_TAKEOFF: takeoff,
    mavlink.MAV_CMD_NAV_LAND: land,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: rtl,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM: loiter_unlim,
    mavlink.MAV_CMD_DO_REPOSITION: reposition,
    mavlink.MAV_CMD_CONDITION_YAW: condition_yaw,
    mavlink.MAV_CMD_DO_SET_HOME: set_home,
    mavlink.MAV_CMD_MISSION_START: mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    mavlink.MAV_CMD_DO_PAUSE_CONTINUE: pause_continue,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: request_message,
    mavlink.MAV_CMD_GET_HOME_POSITION: get_home_position,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: autopilot_capabilities,
    mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: lockstep_reboot.cmd_reboot,
    MAV_CMD_USER_1: lockstep_reboot.cmd_lockstep,
}
