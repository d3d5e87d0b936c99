"""The time loop: simulated time in chunks of physics steps that end at the next due event, sockets between.

Real time or a speed-up follows the wall clock; lock-step advances only on MAV_CMD_USER_1 (``lockstep_reboot``).
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING, Any

from sim_bridge.endpoint import boot, param_protocol, telemetry
from sim_bridge.endpoint.transport import UdpOutEndpoint

if TYPE_CHECKING:
    from sim_bridge.endpoint.server import Server

log = logging.getLogger("sim_bridge.endpoint")

VEHICLE_TICK_S = 0.05
HEARTBEAT_PERIOD_S = 1.0
TIMESYNC_PERIOD_S = 10.0
LOCKSTEP_FLUSH_BYTES = 16384  # during a lock-step advance, output leaves in batches of about this size
MAX_CHUNK_STEPS = 20  # physics steps between two socket polls in real-time / speed-up mode
MAX_REALTIME_LAG_S = 1.0  # wall seconds of backlog after which real-time mode drops the backlog


def next_event_s(srv: Server) -> float:
    if srv.reboot_done_s is not None:
        return srv.reboot_done_s
    t = min(srv.next_tick_s, srv.next_heartbeat_s, srv.next_timesync_s)
    for ls in srv.links.values():
        for s in ls.streams.values():
            if s.next_due_s < t:
                t = s.next_due_s
    return t


def run_until(srv: Server, target_steps: int) -> None:
    """Simulate up to step ``target_steps``, sending telemetry as it falls due."""
    eps = 1e-9
    while srv.steps < target_steps and not srv.stopping:
        now_s = srv.steps * srv.dt_s
        service_events(srv, now_s)
        next_s = next_event_s(srv)
        k = max(1, int(math.ceil((next_s - now_s) / srv.dt_s - eps)))
        k = min(k, target_steps - srv.steps)
        srv.sim.step(k)
        srv.steps += k
        srv.flush(LOCKSTEP_FLUSH_BYTES if srv.lockstep else 0)
    if not srv.stopping:
        service_events(srv, srv.steps * srv.dt_s)
    srv.flush()


def service_events(srv: Server, now_s: float) -> None:
    eps = 1e-9
    if srv.reboot_done_s is not None:
        if now_s + eps < srv.reboot_done_s:
            return
        finish_reboot(srv, now_s)
    v = srv.vehicle
    if now_s + eps >= srv.next_tick_s:
        v.update()
        srv.mission.update()
        srv.next_tick_s = now_s + VEHICLE_TICK_S
    if now_s + eps >= srv.next_heartbeat_s:
        srv.send_all(telemetry.heartbeat(v))
        srv.next_heartbeat_s += HEARTBEAT_PERIOD_S
        if srv.next_heartbeat_s <= now_s:
            srv.next_heartbeat_s = now_s + HEARTBEAT_PERIOD_S
    if now_s + eps >= srv.next_timesync_s:
        srv.send_all(telemetry.timesync_request(v))
        srv.next_timesync_s = now_s + TIMESYNC_PERIOD_S
    cache: dict[int, Any] = {}
    for ls in list(srv.links.values()):
        for msg_id, s in ls.streams.items():
            if now_s + eps < s.next_due_s:
                continue
            s.next_due_s += s.interval_s
            if s.next_due_s <= now_s:
                s.next_due_s = now_s + s.interval_s
            if msg_id not in cache:
                cache[msg_id] = telemetry.BUILDERS[msg_id](v)
            built = cache[msg_id]
            if built is not None:
                ls.channel.send(built)


def announce_to_silent_udpout(srv: Server) -> None:
    """Lock-step only: a udpout peer that has not spoken yet may have missed our first HEARTBEAT and
    cannot reach us before it hears one; repeat it (about twice a wall second) until it answers."""
    for ep in srv.endpoints:
        if isinstance(ep, UdpOutEndpoint) and not ep.heard and srv.reboot_done_s is None:
            ls = srv.links.get(id(ep.peer))
            if ls is not None:
                ls.channel.send(telemetry.heartbeat(srv.vehicle))
                ep.peer.flush()


def run(srv: Server) -> None:
    """Serve until stop() or a signal."""
    if srv.lockstep:
        log.info("lock-step: simulated time advances only on MAV_CMD_USER_1 (param1 = seconds)")
        service_events(srv, srv.steps * srv.dt_s)
        while not srv.stopping:
            srv.poll(0.005 if param_protocol.param_lists_pending(srv) else 0.5)
            srv.housekeeping()
            announce_to_silent_udpout(srv)
        return
    log.info("running at %gx real time", srv.speedup)
    wall0 = time.monotonic()
    steps0 = srv.steps
    last_housekeeping = wall0
    while not srv.stopping:
        now = time.monotonic()
        target = steps0 + int((now - wall0) * srv.speedup / srv.dt_s)
        behind_steps = target - srv.steps
        if behind_steps > 0:
            if behind_steps * srv.dt_s > MAX_REALTIME_LAG_S * srv.speedup:
                if not srv.lag_warned:
                    log.warning("cannot keep up with %gx real time; running as fast as possible", srv.speedup)
                    srv.lag_warned = True
                wall0, steps0 = now, srv.steps
                target = srv.steps + MAX_CHUNK_STEPS
            # bounded chunk: about 5 ms of wall time at the nominal speed-up, never more than
            # MAX_CHUNK_STEPS, so the sockets are polled often whatever the speed-up
            chunk = min(MAX_CHUNK_STEPS, max(1, int(0.005 * srv.speedup / srv.dt_s) + 1))
            chunk_end = min(target, srv.steps + chunk)
            run_until(srv, chunk_end)
            srv.poll(0.0)
        else:
            wait_s = ((srv.steps + 1 - steps0) * srv.dt_s / srv.speedup) - (now - wall0)
            srv.poll(min(max(wait_s, 0.0), 0.05))
        if now - last_housekeeping > 1.0:
            last_housekeeping = now
            srv.housekeeping()


def finish_reboot(srv: Server, now_s: float) -> None:
    """The reboot's silence is over: the loop's timers start again from now and the vehicle boots."""
    srv.reboot_done_s = None
    srv.next_tick_s = now_s
    srv.next_heartbeat_s = now_s
    srv.next_timesync_s = now_s + TIMESYNC_PERIOD_S
    log.info("reboot complete: autopilot clock at %.1f s", srv.vehicle.time_s)
    boot.boot_messages(srv.vehicle)
