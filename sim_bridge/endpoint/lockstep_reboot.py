"""The vehicle's reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN) and the simulator's lock-step advance (MAV_CMD_USER_1).

Both change the time loop's state: a reboot silences every link for REBOOT_SILENT_S, an advance runs the clock.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

from sim_bridge.endpoint import boot, timeloop
from sim_bridge.endpoint.copter import ACCEPTED, DENIED, FAILED, UNSUPPORTED
from sim_bridge.endpoint.routing import Router

if TYPE_CHECKING:
    from sim_bridge.endpoint.commands import Command
    from sim_bridge.endpoint.links import LinkState
    from sim_bridge.endpoint.server import Server

log = logging.getLogger("sim_bridge.endpoint")

MAV_CMD_USER_1 = 31010
MAX_LOCKSTEP_ADVANCE_S = 3600.0
# MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: simulated seconds the rebooting vehicle is silent (SITL's process starts
# again: its links go quiet for about this long), and the param6/y value that forces a reboot when armed
# (GCS_MAVLINK::handle_preflight_reboot's magic_force_reboot_value)
REBOOT_SILENT_S = 1.0
MAGIC_FORCE_REBOOT = 20190226


def cmd_reboot(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> int:
    """GCS_MAVLINK::handle_preflight_reboot (4.6): armed → FAILED, no STATUSTEXT, unless param6 (COMMAND_INT
    y) is 20190226; param1 other than 1 (reboot) or 3 (reboot to the bootloader: SITL just reboots) →
    UNSUPPORTED (a shutdown, 2, included); else the ACK ACCEPTED goes to the sender and the vehicle
    reboots (``reboot``)."""
    forced = math.isfinite(cmd.p[5]) and int(cmd.p[5]) == MAGIC_FORCE_REBOOT
    if srv.vehicle.armed and not forced:
        return FAILED
    if cmd.p[0] not in (1.0, 3.0):
        return UNSUPPORTED
    sysid = msg.get_srcSystem()
    srv.after_ack = lambda: reboot(srv, sysid)
    return ACCEPTED


def reboot(srv: Server, by_sysid: int) -> None:
    """The vehicle reboots: its ACK leaves first, then every link is silent for REBOOT_SILENT_S simulated
    seconds (no HEARTBEAT, no telemetry, input dropped); the autopilot's RAM is gone: its clock, home,
    streams, parameter-list queues, mission transfers, routes (``boot.reboot`` has the vehicle's part).
    Parameters and the stored mission persist. The process and its sockets stay up."""
    log.warning("reboot commanded by sysid %d: the vehicle restarts (links silent for %.1f s)", by_sysid,
                REBOOT_SILENT_S)
    srv.flush()  # the ACK (and anything queued before it) goes out before the silence
    boot.reboot(srv.vehicle)
    srv.router = Router()
    for ls in srv.links.values():
        ls.active = False
        ls.streams.clear()
        ls.param_next = None
        srv.mission.forget_channel(ls, "the vehicle rebooted")
    srv.reboot_done_s = srv.sim.time_s + REBOOT_SILENT_S


def cmd_lockstep(srv: Server, ls: LinkState, msg: Any, cmd: Command) -> None:
    seconds = cmd.p[0]
    if not srv.lockstep:
        log.info("MAV_CMD_USER_1 (lock-step advance) refused: sim-bridge runs without --lockstep")
        srv.ack(ls, msg, cmd.command, UNSUPPORTED)
        return
    if not math.isfinite(seconds) or seconds < 0 or seconds > MAX_LOCKSTEP_ADVANCE_S:
        log.warning("lock-step advance of %r s refused (0..%g s)", seconds, MAX_LOCKSTEP_ADVANCE_S)
        srv.ack(ls, msg, cmd.command, DENIED)
        return
    timeloop.run_until(srv, srv.steps + int(round(seconds / srv.dt_s)))
    srv.ack(ls, msg, cmd.command, ACCEPTED if not srv.stopping else FAILED)
