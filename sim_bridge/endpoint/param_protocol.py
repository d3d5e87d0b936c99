"""The parameter protocol (PARAM_REQUEST_LIST / _READ / PARAM_SET, PARAM_VALUE) and what a changed value does.

The table itself is ``params.py``; here its wire side: paced list answers per link, and wind or SYSID changes.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.endpoint import boot
from sim_bridge.endpoint.copter import SEV_WARNING
from sim_bridge.endpoint.params import WIND_PARAMS, ParamError

if TYPE_CHECKING:
    from sim_bridge.endpoint.links import LinkState
    from sim_bridge.endpoint.server import Server

log = logging.getLogger("sim_bridge.endpoint")

# PARAM_REQUEST_LIST answers leave a per-link queue (GCS_MAVLINK::queued_param_send), paced in wall time:
# ArduPilot SITL sends about 2,200 PARAM_VALUE/s over TCP (221 per 0.1 s in the reference recording). The
# burst lets a whole list of ours (71) leave at once; a repeated request restarts the queue, so a flood of
# requests never multiplies the output.
PARAM_LIST_RATE_HZ = 2200.0
PARAM_LIST_BURST = 128


def param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0].strip()


def param_changed(srv: Server, name: str, value: float) -> None:
    if not srv.ready:
        return
    if name in WIND_PARAMS:
        apply_wind(srv, log_it=True)
    if name == "SYSID_THISMAV":
        for ls in srv.links.values():
            ls.channel.set_system_id(int(value))


def apply_wind(srv: Server, log_it: bool) -> None:
    p = srv.params
    force_n, speed_mps = p.get("SIM_WIND_FORCE"), p.get("SIM_WIND_SPD")
    heading = math.radians(p.get("SIM_WIND_DIR"))
    turb = p.get("SIM_WIND_TURB")
    if force_n > 0:
        srv.sim.set_wind_speed(0, speed_mps=0.0, from_heading_rad=heading)
        srv.sim.set_wind(0, force_n=force_n, from_heading_rad=heading)
        what = f"{force_n:g} N"
    else:
        srv.sim.set_wind(0, force_n=0.0, from_heading_rad=heading)
        srv.sim.set_wind_speed(0, speed_mps=speed_mps, from_heading_rad=heading)
        what = f"{speed_mps:g} m/s"
    srv.sim.set_turbulence(0, intensity=turb)
    if log_it:
        log.info("wind: %s from %g deg, gusts %g rms", what, p.get("SIM_WIND_DIR"), turb)


def param_value(srv: Server, name: str, index: int) -> Any:
    return mavlink.MAVLink_param_value_message(name.encode(), srv.params.get(name),
                                               srv.params.param_type(name), len(srv.params), index)


def on_param_request_list(srv: Server, ls: LinkState, msg: Any) -> None:
    if ls.param_next is None:
        log.info("parameter list requested by sysid %d (%d parameters)", msg.get_srcSystem(), len(srv.params))
        # ArduPilot sends the banner on every request; a repeat while the list is still going out gets
        # none here, so a flood of requests cannot turn into a flood of STATUSTEXTs
        for severity, text in boot.banner(str(srv.sim.airframe["name"])):
            srv.statustext(severity, text, link=ls)
    ls.param_next = 0  # GCS_MAVLINK::handle_param_request_list starts the queue again


def send_param_lists(srv: Server) -> None:
    """Send what each link's parameter-list queue may send now (token bucket in wall time)."""
    now = time.monotonic()
    names = srv.params.names
    for ls in srv.links.values():
        if ls.param_next is None:
            continue
        elapsed = max(now - ls.param_refilled_wall_s, 0.0)
        ls.param_tokens = min(ls.param_tokens + elapsed * PARAM_LIST_RATE_HZ, float(PARAM_LIST_BURST))
        ls.param_refilled_wall_s = now
        end = min(len(names), ls.param_next + int(ls.param_tokens))
        for i in range(ls.param_next, end):
            ls.channel.send(param_value(srv, names[i], i))
        ls.param_tokens -= end - ls.param_next
        ls.param_next = end if end < len(names) else None


def param_lists_pending(srv: Server) -> bool:
    return any(ls.param_next is not None for ls in srv.links.values())


def on_param_request_read(srv: Server, ls: LinkState, msg: Any) -> None:
    if msg.param_index >= 0:
        if msg.param_index >= len(srv.params):
            log.info("PARAM_REQUEST_READ index %d out of range (%d parameters)", msg.param_index,
                     len(srv.params))
            return
        ls.channel.send(param_value(srv, srv.params.names[msg.param_index], msg.param_index))
        return
    name = param_name(msg.param_id)
    if name not in srv.params:
        log.info("PARAM_REQUEST_READ for unknown parameter %r", name)
        return
    ls.channel.send(param_value(srv, name, 65535))


def on_param_set(srv: Server, ls: LinkState, msg: Any) -> None:
    name = param_name(msg.param_id)
    if name in srv.params and not math.isfinite(msg.param_value):
        # GCS_MAVLINK::handle_param_set: a NaN or infinite value is dropped without an answer
        log.info("PARAM_SET %s = %r ignored (not finite)", name, msg.param_value)
        return
    if name not in srv.params:
        log.info("PARAM_SET of unknown parameter %r ignored", name)
        srv.statustext(SEV_WARNING, f"Param {name} unknown")
        return
    try:
        old = srv.params.get(name)
        new = srv.params.set(name, msg.param_value)
        if new != old:
            log.info("parameter %s = %g (was %g, set by sysid %d)", name, new, old, msg.get_srcSystem())
    except ParamError as exc:
        log.warning("PARAM_SET refused: %s", exc)
        srv.statustext(SEV_WARNING, f"Param {name}: value refused")
    # ArduPilot answers with the stored value on every link (unchanged when refused)
    srv.send_all(param_value(srv, name, 65535))
