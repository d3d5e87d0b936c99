"""Opening a MAVLink connection to a vehicle for the mission CLI (transport only, no mission logic).

URLs as MAVProxy spells them (``mission.link_url``): ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen),
``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send to), ``udp:`` (= udpin), ``udpbcast:``, or a serial
device ``/dev/ttyACM0[,BAUD]`` (or ``:BAUD``, as the daemon's ``link.url`` spells it; ``COM3:57600``).
"""

from __future__ import annotations

import contextlib
import io
import os
import time
from dataclasses import dataclass

from mission.link_url import LinkUrlError, parse_link_url
from mission.model import Origin

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_CMD_REQUEST_MESSAGE = 512
MSG_ID_HEARTBEAT = 0
MSG_ID_HOME_POSITION = 242
MSG_ID_GPS_GLOBAL_ORIGIN = 49
_HOME_ASK_PERIOD_S = 0.5


class LinkError(RuntimeError):
    """The vehicle could not be reached; the message says which URL and why."""


@dataclass
class VehicleLink:
    """An open connection that has seen the vehicle's HEARTBEAT.

    :param conn: the pymavlink connection
    :param target_system: the vehicle's system id
    :param target_component: the autopilot's component id
    """

    conn: object
    target_system: int
    target_component: int

    def close(self) -> None:
        """Close the connection."""
        try:
            self.conn.close()
        except Exception:  # closing a broken socket must not mask the real error
            pass

    def announce(self) -> None:
        """Ask for the vehicle's HEARTBEAT (MAV_CMD_REQUEST_MESSAGE, to every system), so that a vehicle
        listening on UDP learns our address.

        Not a HEARTBEAT of our own: ArduPilot's GCS failsafe (FS_GCS_ENABLE) starts watching SYSID_MYGCS (255,
        our default id) at its first HEARTBEAT, so a tool that sent some and then exited would, FS_GCS_TIMEOUT
        later, set off the failsafe: RTL or LAND in flight, "PreArm: GCS failsafe on" on the ground."""
        self.conn.mav.command_long_send(self.target_system, 0, MAV_CMD_REQUEST_MESSAGE, 0, MSG_ID_HEARTBEAT,
                                        0, 0, 0, 0, 0, 0)

    def home(self, timeout_s: float = 3.0) -> Origin | None:
        """The vehicle's home (HOME_POSITION), else its EKF origin (GPS_GLOBAL_ORIGIN), or None if it has neither.

        Both are asked for together (MAV_CMD_REQUEST_MESSAGE, again every 0.5 s), so a vehicle with neither is
        known after ``timeout_s``, not after one wait per message. An origin alone is kept while HOME_POSITION
        has one more ask to arrive: ArduPilot sets home together with the origin, but it answers each request
        on its own.

        :param timeout_s: how long to wait in all (s)
        """
        names = {MSG_ID_HOME_POSITION: "HOME_POSITION", MSG_ID_GPS_GLOBAL_ORIGIN: "GPS_GLOBAL_ORIGIN"}
        deadline = time.monotonic() + timeout_s
        next_ask = 0.0
        origin: Origin | None = None
        origin_until = deadline
        while time.monotonic() < min(deadline, origin_until):
            if time.monotonic() >= next_ask:
                for msg_id in names:
                    self.conn.mav.command_long_send(self.target_system, self.target_component,
                                                    MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0)
                next_ask = time.monotonic() + _HOME_ASK_PERIOD_S
            msg = self.conn.recv_match(type=list(names.values()), blocking=True, timeout=0.1)
            if msg is None or msg.get_srcSystem() != self.target_system:
                continue
            if msg.latitude == 0 and msg.longitude == 0:  # ArduPilot's zeros: not set yet
                continue
            found = Origin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
            if msg.get_type() == "HOME_POSITION":
                return found
            if origin is None:
                origin = found
                origin_until = time.monotonic() + 2 * _HOME_ASK_PERIOD_S
        return origin


def open_link(url: str, source_system: int = 255, source_component: int = 190, target_system: int | None = None,
              heartbeat_timeout_s: float = 10.0) -> VehicleLink:
    """Connect and wait for the vehicle's HEARTBEAT.

    :param url: MAVProxy-style URL (see module docstring)
    :param source_system: our system id (255: a GCS, what ArduPilot's SYSID_MYGCS expects)
    :param source_component: our component id (190: MAV_COMP_ID_MISSIONPLANNER)
    :param target_system: only accept this vehicle; None = the first autopilot heard
    :param heartbeat_timeout_s: how long to wait for the HEARTBEAT (s)
    :raises LinkError: bad URL, connection refused, or no HEARTBEAT in time
    """
    try:
        parsed = parse_link_url(url)
    except LinkUrlError as exc:
        raise LinkError(f"connection URL {url!r} not understood: {exc.why}") from None
    # Imported here: pymavlink's mavutil reads MAVLINK20 from the environment when it loads its dialect.
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    chatter = io.StringIO()
    try:
        # pymavlink prints its TCP connect retries to stdout; keep our one-line contract
        with contextlib.redirect_stdout(chatter):
            if parsed.kind != "serial":
                conn = mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                                  autoreconnect=False, dialect="ardupilotmega", retries=1)
            else:  # a serial port: opened here, as mavlink_connection takes any name with a ':' for a UDP host
                mavutil.set_dialect("ardupilotmega")
                conn = mavutil.mavserial(parsed.device, baud=parsed.baud, source_system=source_system,
                                         source_component=source_component)
    except (OSError, ValueError) as exc:
        raise LinkError(f"cannot open {url}: {getattr(exc, 'strerror', None) or exc}") from None
    link = VehicleLink(conn, target_system or 0, 1)
    deadline = time.monotonic() + heartbeat_timeout_s
    next_beat = 0.0
    try:
        while time.monotonic() < deadline:
            if time.monotonic() >= next_beat:
                link.announce()
                next_beat = time.monotonic() + 1.0
            msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if msg is None or msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type == MAV_TYPE_GCS:
                continue
            if target_system and msg.get_srcSystem() != target_system:
                continue
            link.target_system = msg.get_srcSystem()
            link.target_component = msg.get_srcComponent()
            return link
    except OSError as exc:
        link.close()
        raise LinkError(f"{url}: {exc.strerror or exc}") from None
    link.close()
    raise LinkError(f"no HEARTBEAT from a vehicle on {url} within {heartbeat_timeout_s:g} s")
