"""The small MAVLink messages the vehicle answers outside the command, parameter and mission protocols.

HEARTBEAT, SET_MODE, SET_POSITION_TARGET_*, RC override, data-stream rates, TIMESYNC, MAVFTP (refused), signing.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.endpoint import commands, param_protocol, telemetry
from sim_bridge.endpoint.copter import SEV_WARNING
from sim_bridge.endpoint.modes import guided

if TYPE_CHECKING:
    from sim_bridge.endpoint.links import LinkState
    from sim_bridge.endpoint.server import Server

log = logging.getLogger("sim_bridge.endpoint")

# MAVFTP opcodes and errors (mavlink.io/en/services/ftp.html)
_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS, _FTP_OPEN_FILE_RO = 1, 2, 4
_FTP_ACK, _FTP_NAK = 128, 129
_FTP_ERR_UNKNOWN_COMMAND, _FTP_ERR_FILE_NOT_FOUND = 7, 10


def handler_table(srv: Server) -> dict[str, Callable[[LinkState, Any], None]]:
    """Message type → handler (link, message) for every message the vehicle acts on."""
    mission = srv.mission
    return {
        "HEARTBEAT": lambda ls, m: on_heartbeat(srv, ls, m),
        "COMMAND_LONG": lambda ls, m: commands.on_command_long(srv, ls, m),
        "COMMAND_INT": lambda ls, m: commands.on_command_int(srv, ls, m),
        "SET_MODE": lambda ls, m: on_set_mode(srv, ls, m),
        "SET_POSITION_TARGET_LOCAL_NED": lambda ls, m: on_target_local(srv, ls, m),
        "SET_POSITION_TARGET_GLOBAL_INT": lambda ls, m: on_target_global(srv, ls, m),
        "REQUEST_DATA_STREAM": lambda ls, m: on_request_data_stream(srv, ls, m),
        "RC_CHANNELS_OVERRIDE": lambda ls, m: on_rc_override(srv, ls, m),
        "PARAM_REQUEST_LIST": lambda ls, m: param_protocol.on_param_request_list(srv, ls, m),
        "PARAM_REQUEST_READ": lambda ls, m: param_protocol.on_param_request_read(srv, ls, m),
        "PARAM_SET": lambda ls, m: param_protocol.on_param_set(srv, ls, m),
        "MISSION_COUNT": mission.handle_count,
        "MISSION_ITEM_INT": lambda ls, m: mission.handle_item(ls, m, True),
        "MISSION_ITEM": lambda ls, m: mission.handle_item(ls, m, False),
        "MISSION_REQUEST_LIST": mission.handle_request_list,
        "MISSION_REQUEST_INT": lambda ls, m: mission.handle_request(ls, m, True),
        "MISSION_REQUEST": lambda ls, m: mission.handle_request(ls, m, False),
        "MISSION_CLEAR_ALL": mission.handle_clear_all,
        "MISSION_SET_CURRENT": mission.handle_set_current,
        "MISSION_ACK": mission.handle_ack,
        "TIMESYNC": lambda ls, m: on_timesync(srv, ls, m),
        "FILE_TRANSFER_PROTOCOL": lambda ls, m: on_ftp(srv, ls, m),
        "SETUP_SIGNING": lambda ls, m: on_setup_signing(srv, ls, m),
    }


def on_setup_signing(srv: Server, ls: LinkState, msg: Any) -> None:
    """GCS_MAVLINK::handle_setup_signing: refused while armed; otherwise the key (and initial timestamp)
    takes effect at once on every link, and an all-zero key with timestamp 0 turns signing off. With
    signing on, this message itself was accepted only because it was correctly signed."""
    if srv.vehicle.armed:
        srv.statustext(SEV_WARNING, "ERROR: Won't setup signing when armed", link=ls)
        return
    key = bytes(msg.secret_key)
    timestamp = int(msg.initial_timestamp)
    if timestamp == 0 and not any(key):
        srv.signing_key = None
        for link in srv.links.values():
            link.channel.disable_signing()
        log.info("signing disabled by SETUP_SIGNING from sysid %d", msg.get_srcSystem())
        return
    srv.signing_key, srv.signing_timestamp = key, timestamp
    for link in srv.links.values():
        link.channel.enable_signing(key, link.link_id, srv.signing_streams, timestamp)
    log.info("signing key set by SETUP_SIGNING from sysid %d", msg.get_srcSystem())


def on_heartbeat(srv: Server, ls: LinkState, msg: Any) -> None:
    srv.vehicle.heartbeat_from(msg.get_srcSystem())


def on_ftp(srv: Server, ls: LinkState, msg: Any) -> None:
    """MAVFTP is not served: every request gets a NAK at once (FileNotFound for opens, as for a missing
    @PARAM/param.pck), so MAVProxy and QGC fall back to PARAM_REQUEST_LIST without waiting for timeouts."""
    payload = bytes(msg.payload)
    if len(payload) < 12:
        return
    seq, session, opcode = struct.unpack_from("<HBB", payload)
    if opcode in (_FTP_TERMINATE_SESSION, _FTP_RESET_SESSIONS):
        reply_op, data = _FTP_ACK, b""
    else:
        reply_op = _FTP_NAK
        data = bytes([_FTP_ERR_FILE_NOT_FOUND if opcode == _FTP_OPEN_FILE_RO else _FTP_ERR_UNKNOWN_COMMAND])
    header = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, reply_op, len(data), opcode, 0, 0, 0)
    body = (header + data).ljust(251, b"\0")
    ls.channel.send(mavlink.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(),
                                                                   msg.get_srcComponent(), list(body)))


def on_timesync(srv: Server, ls: LinkState, msg: Any) -> None:
    if msg.tc1 == 0:
        ls.channel.send(mavlink.MAVLink_timesync_message(int(round(srv.vehicle.time_s * 1e9)), msg.ts1))


def on_set_mode(srv: Server, ls: LinkState, msg: Any) -> None:
    if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        srv.vehicle.set_mode(int(msg.custom_mode), f"SET_MODE from sysid {msg.get_srcSystem()}")
    else:
        log.info("SET_MODE without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED ignored (base_mode %d)", msg.base_mode)


def on_target_local(srv: Server, ls: LinkState, msg: Any) -> None:
    srv.vehicle.set_position_target_local(
        msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz),
        (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)


def on_target_global(srv: Server, ls: LinkState, msg: Any) -> None:
    guided.set_position_target_global(
        srv.vehicle, msg.coordinate_frame, msg.type_mask, msg.lat_int, msg.lon_int, msg.alt,
        (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)


def on_rc_override(srv: Server, ls: LinkState, msg: Any) -> None:
    """GCS_MAVLINK::handle_rc_channels_override: only from SYSID_MYGCS, dropped silently otherwise."""
    if msg.get_srcSystem() != int(srv.params.get("SYSID_MYGCS")):
        log.debug("RC_CHANNELS_OVERRIDE from sysid %d ignored (SYSID_MYGCS is %d)", msg.get_srcSystem(),
                  int(srv.params.get("SYSID_MYGCS")))
        return
    srv.vehicle.rc_override([int(getattr(msg, f"chan{i}_raw", 0) or 0) for i in range(1, 19)])


def on_request_data_stream(srv: Server, ls: LinkState, msg: Any) -> None:
    rate_hz = float(msg.req_message_rate) if msg.start_stop else 0.0
    if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL:
        groups = list(telemetry.STREAM_GROUPS.values())
    elif msg.req_stream_id in telemetry.STREAM_GROUPS:
        groups = [telemetry.STREAM_GROUPS[msg.req_stream_id]]
    else:
        log.info("REQUEST_DATA_STREAM for unknown stream %d ignored", msg.req_stream_id)
        return
    for group in groups:
        for msg_id in group:
            srv.set_interval(ls, msg_id, 1.0 / rate_hz if rate_hz > 0 else None)
