"""AUTO (mode_auto.cpp, AP_Mission): flies the stored mission one navigation command at a time.

The mission server stores the items (``mission_server.py``); ``MissionRunner`` keeps AP_Mission's place in them.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from mission.mavlink_vocab import MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT
from sim_bridge.endpoint import arming
from sim_bridge.endpoint.copter import SEV_CRITICAL, SEV_INFO, SEV_WARNING, Mode
from sim_bridge.endpoint.modes import land
from sim_bridge.endpoint.modes.rtl import RtlState

if TYPE_CHECKING:
    from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")

# mission commands the runner flies
CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_LOITER_TURNS, CMD_LOITER_TIME = 16, 17, 18, 19
CMD_RTL, CMD_LAND, CMD_TAKEOFF = 20, 21, 22
CMD_CONDITION_YAW = 115
NAV_LAST, CMD_NAV_SET_YAW_SPEED = 95, 213  # AP_Mission::is_nav_cmd
NAV_COMMANDS = frozenset({CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_LOITER_TURNS, CMD_LOITER_TIME, CMD_RTL, CMD_LAND,
                          CMD_TAKEOFF})



def enter(vehicle: Vehicle) -> None:
    vehicle.mission.start()


def update(vehicle: Vehicle) -> None:
    vehicle.mission.update()


class MissionRunner:
    """AUTO: flies the stored mission items (seq 0 = home) one navigation command at a time.

    Simplified: DO_* commands are skipped with a log line (DO_CHANGE_SPEED included: the speed stays
    WPNAV_SPEED); LOITER_TURNS holds position for as many seconds as turns instead of circling.
    """

    def __init__(self, v: Vehicle) -> None:
        self.v = v
        self.items: list[Any] = []
        self.current_seq = 0
        self.active = False
        self.complete = False  # AP_Mission MISSION_COMPLETE: the last item was done (until restarted)
        # AP_Mission::get_current_nav_cmd().index: seq of the navigation command last started, None (ArduPilot's
        # AP_MISSION_CMD_INDEX_NONE) until a mission runs or after it is cleared
        self.nav_index: int | None = None
        self._nav_item: Any | None = None  # AP_Mission::_nav_cmd: the command being flown, as read at its start
        self._target_ned: np.ndarray | None = None
        self._reached_s: float | None = None
        self._phase = ""
        self._rtl: RtlState | None = None
        self.paused = False  # wp_nav->paused(): DO_PAUSE_CONTINUE in the WP submode

    def pause(self) -> bool:
        """ModeAuto::pause: refused when already paused, outside the WP submode, or once the waypoint is
        reached; else the vehicle stops where it can (wp_nav->set_pause)."""
        if not self.active or self.paused or not self._in_wp_submode() or self._reached_s is not None:
            return False
        self.paused = True
        if self.v.flying():
            self.v.sim.brake(0)
        log.info("AUTO paused at mission item %d", self.current_seq)
        return True

    def resume(self) -> None:
        """ModeAuto::resume (wp_nav->set_resume): fly on to the current target."""
        if not self.paused:
            return
        self.paused = False
        if self._target_ned is not None and self.active:
            self.v.sim.set_target(0, position_ned_m=self._target_ned)
        log.info("AUTO resumed")

    def items_written(self, items: list[Any]) -> None:
        """The stored mission changed under the runner: an upload writes each item as it arrives and
        MISSION_COUNT truncates (MissionItemProtocol_Waypoints::replace_item / append_item / truncate).

        AP_Mission keeps its place (``_nav_cmd``): a stopped mission resumes at the same index of the new
        list, and a running one goes on with the command it cached. In AUTO, ModeAuto::run's
        AP_Mission_ChangeDetector::check_for_mission_change compares the current and next two navigation
        commands; if they changed in the WP submode, AP_Mission::restart_current_nav_cmd re-reads the current
        index from storage ("Auto mission changed, restarted command"), or fails when that index is no
        longer stored ("... but failed to restart command") and the cached command is flown to its end.
        """
        before = self._upcoming_nav()
        self.items = list(items)
        if not self.active or self._upcoming_nav() == before:
            return
        if not self._in_wp_submode():
            return
        if 1 <= self.current_seq < len(self.items):
            self.v.say(SEV_CRITICAL, "Auto mission changed, restarted command")
            self._begin(self.current_seq)
        else:
            self.v.say(SEV_CRITICAL, "Auto mission changed but failed to restart command")

    def cleared(self) -> None:
        """AP_Mission::clear (MISSION_CLEAR_ALL; refused while the mission runs): no items, no nav command."""
        self.items = []
        self.current_seq = 0
        self.active = False
        self.complete = False
        self.nav_index = None
        self._nav_item = None

    def _upcoming_nav(self) -> list[tuple[Any, ...]]:
        """The current and next two navigation commands as stored (AP_Mission::is_nav_cmd: id <= 95)."""
        out: list[tuple[Any, ...]] = []
        for item in self.items[max(self.current_seq, 1):]:
            if item.command <= NAV_LAST or item.command == CMD_NAV_SET_YAW_SPEED:
                out.append((item.command, item.frame, item.param1, item.param2, item.param3, item.param4,
                            *item.xy_int(), item.z))
                if len(out) == 3:
                    break
        return out

    def _in_wp_submode(self) -> bool:
        """ModeAuto's SubMode::WP: waypoints, LOITER_UNLIM / LOITER_TIME (wp_start) and LAND flying to its
        location; LOITER_TURNS circles, TAKEOFF, LAND's descent and RTL have submodes of their own."""
        item = self._nav_item
        if item is None:
            return False
        if self._phase == "fly":
            return item.command in (CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_LOITER_TIME)
        return self._phase == "land_approach" and not (item.x == 0 and item.y == 0)

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(len(self.items), 1):
            return False
        self.current_seq = seq
        self.complete = False  # AP_Mission::set_current_cmd: a finished mission resumes at the requested seq
        if self.v.mode == Mode.AUTO:
            self.start()
        self.v.events.broadcast("MISSION_CURRENT")
        return True

    def first_nav(self) -> Any | None:
        for item in self.items[1:]:
            if item.command in NAV_COMMANDS:
                return item
        return None

    def refusal(self) -> str | None:
        """ModeAuto::init's checks (they apply only when armed, as Copter::set_mode skips them disarmed)."""
        if not self.v.armed:
            return None
        if len(self.items) <= 1:
            return "init failed"
        if self.v.landed:
            first = self.first_nav()
            if first is None or first.command != CMD_TAKEOFF:
                self.v.say(SEV_CRITICAL, "Auto: Missing Takeoff Cmd")
                return "init failed"
        return None

    def is_taking_off(self) -> bool:
        return self.active and self._phase == "takeoff"

    def is_landing(self) -> bool:
        return self.active and (self._phase == "land" or (self._rtl is not None and self._rtl.phase == "land"))

    def start(self) -> None:
        """AP_Mission::resume (MIS_RESTART 0): from the start after MISSION_COMPLETE, without a nav command, or
        when the nav command's index is no longer stored (read_cmd_from_storage fails); else at that index."""
        if self.complete or self.current_seq < 1 or self.current_seq >= len(self.items):
            self.current_seq = 1
        self.active = True
        self.complete = False
        self._begin(self.current_seq)

    def _item_target(self, item: Any, keep_alt: bool = False) -> np.ndarray | None:
        v = self.v
        pos = v.position_ned_m
        if item.x == 0 and item.y == 0:
            north, east = pos[0], pos[1]
        else:
            ned = v.ned_from_global(*item.xy_int(), item.z, item.frame)  # degE7, as Location stores it
            if ned is None:
                return None
            north, east = ned[0], ned[1]
        if keep_alt:
            down = pos[2]
        else:
            ned_z = v.ned_from_global(v.origin.lat_e7, v.origin.lon_e7, item.z, item.frame) \
                if v.origin is not None else None
            if ned_z is None:
                return None
            down = ned_z[2]
            if item.z == 0 and item.frame != MAV_FRAME_GLOBAL and item.frame != MAV_FRAME_GLOBAL_INT \
                    and item.command != CMD_TAKEOFF:
                down = pos[2]  # ArduPilot: altitude 0 means "keep the current altitude"
        return np.array([north, east, down])

    def _begin(self, seq: int) -> None:
        v = self.v
        while seq < len(self.items) and self.items[seq].command not in NAV_COMMANDS:
            log.info("AUTO: mission item %d (command %d) not simulated, skipped", seq, self.items[seq].command)
            seq += 1
        if seq >= len(self.items):
            self._complete()
            return
        self.current_seq = seq
        self.nav_index = seq
        v.events.broadcast("MISSION_CURRENT")
        item = self.items[seq]
        self._nav_item = item
        self._reached_s = None
        self.paused = False
        self._rtl = None
        cmd = item.command
        if cmd == CMD_TAKEOFF:
            target = self._item_target(item)
            if target is None:
                return self._skip_bad(item)
            if not v.flying() and not v.armed:
                return
            target[0], target[1] = v.position_ned_m[0], v.position_ned_m[1]
            if target[2] >= v.position_ned_m[2]:  # already above: done
                self._phase = "takeoff"
                self._target_ned = v.position_ned_m.copy()
            else:
                self._phase = "takeoff"
                self._target_ned = target
            v.wp_target_ned_m = self._target_ned.copy()
            v.sim.set_target(0, position_ned_m=self._target_ned, yaw_rad=v.yaw_rad)
        elif cmd in (CMD_WAYPOINT, CMD_LOITER_TIME, CMD_LOITER_UNLIM, CMD_LOITER_TURNS):
            target = self._item_target(item)
            if target is None:
                return self._skip_bad(item)
            self._phase = "fly"
            self._target_ned = target
            v.wp_target_ned_m = target.copy()
            v.sim.set_target(0, position_ned_m=target)
        elif cmd == CMD_LAND:
            self._phase = "land_approach"
            target = self._item_target(item, keep_alt=True)
            if target is None:
                return self._skip_bad(item)
            self._target_ned = target
            v.wp_target_ned_m = target.copy()
            v.sim.set_target(0, position_ned_m=target)
        elif cmd == CMD_RTL:
            self._phase = "rtl"
            self._rtl = RtlState(v)

    def _skip_bad(self, item: Any) -> None:
        self.v.say(SEV_WARNING, f"Mission item {item.seq} has an unusable position, skipped")
        self._advance()

    def _reached(self) -> None:
        seq = self.current_seq
        self.v.events.broadcast(f"MISSION_ITEM_REACHED:{seq}")
        self.v.say(SEV_INFO, f"Reached command #{seq}")
        self._advance()

    def _advance(self) -> None:
        if self.current_seq + 1 >= len(self.items):
            self._complete()
        else:
            self._begin(self.current_seq + 1)

    def _complete(self) -> None:
        v = self.v
        self.active = False
        self.complete = True
        self._phase = ""
        v.wp_target_ned_m = None
        v.say(SEV_INFO, "Mission complete")
        log.info("AUTO: mission complete")
        if v.flying():
            v.sim.brake(0)

    def update(self) -> None:
        v = self.v
        if not self.active or self.paused:
            return
        item = self._nav_item
        if item is None or not self.items:
            return  # AP_Mission::update does nothing while no command is stored (MISSION_COUNT 0 in flight)
        pos = v.position_ned_m
        if self._phase == "takeoff":
            if v.target_is_reached_z(self._target_ned):
                self._reached()
        elif self._phase == "fly":
            radius_m = item.param2 if item.command == CMD_WAYPOINT and item.param2 > 0 \
                else v.params.get("WPNAV_RADIUS") * 0.01
            if self._reached_s is None:
                if float(np.linalg.norm(pos - self._target_ned)) <= radius_m:
                    self._reached_s = v.time_s
            if self._reached_s is not None:
                if item.command == CMD_LOITER_UNLIM:
                    return
                hold_s = item.param1 if item.command in (CMD_WAYPOINT, CMD_LOITER_TIME, CMD_LOITER_TURNS) else 0.0
                if v.time_s - self._reached_s >= max(hold_s, 0.0):
                    self._reached()
        elif self._phase == "land_approach":
            if float(np.hypot(*(pos[:2] - self._target_ned[:2]))) < 0.5:
                self._phase = "land"
                v.wp_target_ned_m = None
        elif self._phase == "land":
            if v.landed:
                log.info("landed")
                arming.do_disarm(v, "landed by mission")
                self.v.events.broadcast(f"MISSION_ITEM_REACHED:{self.current_seq}")
                self.active = False
                self.complete = self.current_seq + 1 >= len(self.items)
                return
            v.sim.set_target(0, position_ned_m=np.array([self._target_ned[0], self._target_ned[1], np.nan]),
                             velocity_ned_mps=np.array([0.0, 0.0, land.land_speed_mps(v)]))
        elif self._phase == "rtl" and self._rtl is not None:
            self._rtl.update()

