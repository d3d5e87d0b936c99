"""The vehicle side of MAVLink's mission protocol, as ArduPilot's MissionItemProtocol runs it.

Upload: MISSION_COUNT -> we ask MISSION_REQUEST (not _INT, as ArduPilot 4.6 does) for each seq -> the client
answers MISSION_ITEM_INT (or the deprecated MISSION_ITEM) -> MISSION_ACK. As in ArduPilot the stored mission
is changed in place, not swapped at the end: MISSION_COUNT truncates it to the new count
(MissionItemProtocol_Waypoints::truncate -> AP_Mission::truncate; a larger count keeps every old item) and
each accepted item overwrites its seq or is appended (replace_item / append_item), so an upload that times
out or is refused leaves the new items followed by the old ones beyond them. COUNT 0 truncates to nothing
and completes at once ("Flight plan received", ACCEPTED). Unanswered requests are repeated after 1 s; after
8 s without an item the upload ends ("Mission upload timeout", MISSION_ACK OPERATION_CANCELLED). Another
client's MISSION_COUNT meanwhile is DENIED, the same client's restarts the upload. An item of the wrong seq
gets INVALID_SEQUENCE and the upload goes on; an item outside an upload gets ERROR. While an upload runs
MISSION_REQUEST_LIST / MISSION_REQUEST_INT are DENIED, but MISSION_REQUEST is answered from storage.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT per seq -> MISSION_ITEM_INT. Seq 0 is
always the current home (frame 0, z AMSL); frames are stored as ArduPilot stores them (5 -> 0, 6 -> 3,
11 -> 10) and NaN parameters read back as 0.

Deviations, on purpose: transfer timeouts run on wall time (plus simulated time in lock-step), because they
are about link latency and a speed-up must not make a slow client time out; an empty mission (after
COUNT 0 or CLEAR_ALL) is counted as 1 item, home, as ArduPilot 4.7 does (4.6 counts 0); an upload whose TCP
link closes ends at once instead of timing out. Fence (mission_type 1) and rally points (2) are stored by
their own protocols (GeoItemProtocol, as MissionItemProtocol_Fence / _Rally) but do not act on the flight.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mission.copter_storage import STORED_IN_LOCATION, copter_stored
from mission.mavlink_items import WireItem, wire_to_mission, xy_to_int
from sim_bridge.endpoint import navigation
from sim_bridge.endpoint.copter import SEV_INFO, SEV_WARNING
from sim_bridge.endpoint.geo import check_latlng
from sim_bridge.endpoint.geo_items import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY, GeoItemProtocol
from sim_bridge.endpoint.mission_transfer import (
    REQUEST_RETRY_S,
    UPLOAD_TIMEOUT_S,
    Send,
    StatusText,
    TransferClock,
    Upload,
    item_refusal,
)
from sim_bridge.endpoint.vehicle import Vehicle

log = logging.getLogger("sim_bridge.endpoint")

MAX_ITEMS = 700  # ArduPilot's default storage on SITL holds ~700 items

_ACCEPTED_FRAMES = frozenset({0, 2, 3, 5, 6, 10, 11})  # for items stored with a location
LOCATION_ALT_MAX_M = 83000  # AP_Common Location: altitudes are 24-bit cm


class MissionServer:
    """Mission storage and the transfer state machine.

    :param vehicle: gets the stored items (AUTO flies them) and provides home for seq 0
    :param send: sends one message on one channel
    :param statustext: sends a STATUSTEXT to every channel
    :param clock: timeout clock
    """

    def __init__(self, vehicle: Vehicle, send: Send, statustext: StatusText, clock: TransferClock) -> None:
        self.vehicle = vehicle
        self.send = send
        self.statustext = statustext
        self.clock = clock
        # AP_Mission's storage, one entry per stored command (len = MIS_TOTAL); seq 0 holds what the client
        # sent but reads back as the live home
        self.items: list[WireItem] = []
        self.upload: Upload | None = None
        self.others = {t: GeoItemProtocol(t, send, statustext, clock)
                       for t in (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY)}
        self._warned_item = False
        self._warned_request = False

    # -- helpers -----------------------------------------------------------------------------------------
    def _ack(self, channel: Any, msg: Any, result: int, mission_type: int = 0) -> None:
        self.send(channel, mavlink.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                               result, mission_type))

    def _text(self, channel: Any, severity: int, text: str) -> None:
        """STATUSTEXT on one link only (GCS_MAVLINK::send_text on the uploading link)."""
        self.send(channel, mavlink.MAVLink_statustext_message(severity, text.encode(), 0, 0))

    def _request(self, up: Upload) -> None:
        self.send(up.channel, mavlink.MAVLink_mission_request_message(up.sysid, up.compid, up.next_seq, 0))
        up.last_request = self.clock.stamp()

    def _busy_for(self, msg: Any) -> bool:
        up = self.upload
        return up is not None and (msg.get_srcSystem() != up.sysid or msg.get_srcComponent() != up.compid)

    def home_item(self) -> WireItem:
        v = self.vehicle
        if v.home is not None:
            lat, lon, alt = v.home.lat_e7, v.home.lon_e7, v.home.alt_amsl_m
        else:
            lat, lon, alt = 0, 0, 0.0
        return WireItem.from_int(seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                                 current=0, autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                                 x=lat, y=lon, z=alt, mission_type=0)

    def item_count(self) -> int:
        return max(len(self.items), 1)

    def stored_item(self, seq: int) -> WireItem:
        if seq == 0:
            return self.home_item()
        return self.items[seq]

    # -- upload -------------------------------------------------------------------------------------------
    def handle_count(self, channel: Any, msg: Any) -> None:
        """MissionItemProtocol::handle_mission_count."""
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != 0:
            if mission_type in self.others:
                self.others[mission_type].handle_count(channel, msg)
            else:
                self._ack(channel, msg, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self._busy_for(msg):
            log.info("mission upload from sysid %d refused: another upload (sysid %d) in progress",
                     msg.get_srcSystem(), self.upload.sysid if self.upload else -1)
            self._ack(channel, msg, mavlink.MAV_MISSION_DENIED)
            return
        if msg.count > MAX_ITEMS:
            # ArduPilot answers before touching anything: an upload the same client was running goes on
            self._ack(channel, msg, mavlink.MAV_MISSION_NO_SPACE)
            self.statustext(SEV_WARNING, f"Only {MAX_ITEMS} items are supported")
            return
        self.upload = None
        count = int(msg.count)
        if len(self.items) > count:  # MissionItemProtocol_Waypoints::truncate -> AP_Mission::truncate(count)
            log.info("mission truncated from %d to %d items by MISSION_COUNT from sysid %d", len(self.items),
                     count, msg.get_srcSystem())
            del self.items[count:]
            self.vehicle.mission.items_written(self.items)
        if count == 0:
            self._text(channel, SEV_INFO, "Flight plan received")  # transfer_is_complete -> complete()
            self._ack(channel, msg, mavlink.MAV_MISSION_ACCEPTED)
            log.info("mission cleared (MISSION_COUNT 0 from sysid %d)", msg.get_srcSystem())
            return
        now = self.clock.stamp()
        self.upload = Upload(channel, msg.get_srcSystem(), msg.get_srcComponent(), count, 0, now, now)
        log.info("mission upload of %d items from sysid %d started", count, msg.get_srcSystem())
        self._request(self.upload)

    def handle_item(self, channel: Any, msg: Any, is_int: bool) -> None:
        """GCS_MAVLINK::handle_mission_item, then MissionItemProtocol::handle_mission_item."""
        mission_type = getattr(msg, "mission_type", 0)
        up = self.upload
        if mission_type == 0 and msg.current in (2, 3):
            self._guided_item(channel, msg, is_int)
            return
        if mission_type != 0:
            if mission_type in self.others:
                self.others[mission_type].handle_item(channel, msg, is_int)
            else:
                self._ack(channel, msg, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if not is_int and not self._warned_item:
            self._warned_item = True
            self.statustext(SEV_WARNING, "got MISSION_ITEM; GCS should send MISSION_ITEM_INT")
        # the answers go out on the upload's link, addressed to the sender (send_mission_ack(msg, ...))
        refusal = item_refusal(up, msg)
        if refusal is not None:
            log.info("MISSION_ITEM seq %d from sysid %d refused: MAV_MISSION_RESULT %d", msg.seq,
                     msg.get_srcSystem(), refusal)
            self._ack(channel if up is None else up.channel, msg, refusal)
            return
        item, result = convert_item(msg, is_int)
        if result == mavlink.MAV_MISSION_ACCEPTED and item is not None:
            result = self._store(item, up)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            log.info("mission upload aborted: item %d refused (MAV_MISSION_RESULT %d); %d items stored", msg.seq,
                     result, len(self.items))
            self._ack(up.channel, msg, result)
            self.upload = None
            return
        up.next_seq += 1
        up.last_receive = self.clock.stamp()
        if up.next_seq >= up.count:
            self._complete(up, msg)
        else:
            self._request(up)

    def _guided_item(self, channel: Any, msg: Any, is_int: bool) -> None:
        """GCS_MAVLINK::handle_mission_item, current 2 ("guided mode" waypoint, MAVProxy's `guided`, Mission
        Planner's fly-to-here) or 3 (altitude change): converted as a mission item (a failure is the ACK's
        result), then handle_guided_request → ACCEPTED or ERROR; current 3 → handle_change_alt_request, which
        Copter does not implement (the target is unchanged) → ACCEPTED. Not part of any upload."""
        item, result = convert_item(msg, is_int)
        if item is not None and msg.current == 2:
            ok = navigation.guided_request(self.vehicle, item)
            result = mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_ERROR
        elif item is not None:
            log.info("altitude change request (mission item current=3) accepted; Copter ignores it")
        self._ack(channel, msg, result)

    def _store(self, item: WireItem, up: Upload) -> int:
        """MissionItemProtocol_Waypoints::replace_item / append_item, with their DO_JUMP check."""
        if item.command == mavlink.MAV_CMD_DO_JUMP:
            target = int(item.param1) if 0 <= item.param1 < 65536 else 0
            if (target >= len(self.items) and target > up.count - 1) or target == 0:
                return mavlink.MAV_MISSION_ERROR
        seq = item.seq
        if seq < len(self.items):
            self.items[seq] = item
        elif seq == len(self.items) and seq < MAX_ITEMS:
            self.items.append(item)
        else:
            return mavlink.MAV_MISSION_ERROR
        self.vehicle.mission.items_written(self.items)
        return mavlink.MAV_MISSION_ACCEPTED

    def _complete(self, up: Upload, msg: Any) -> None:
        self.upload = None
        self._text(up.channel, SEV_INFO, "Flight plan received")  # MissionItemProtocol_Waypoints::complete
        self._ack(up.channel, msg, mavlink.MAV_MISSION_ACCEPTED)
        log.info("mission upload complete: %d items (seq 0 = home) from sysid %d", len(self.items), up.sysid)
        log_summary(self.items)

    def handle_clear_all(self, channel: Any, msg: Any) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != 0:
            if mission_type in self.others:
                self.others[mission_type].handle_clear_all(channel, msg)
            else:  # GCS::get_prot_for_mission_type is null (ALL = 255 included): UNSUPPORTED, nothing cleared
                self._ack(channel, msg, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        # MissionItemProtocol::handle_mission_clear_all: ERROR while receiving, or when AP_Mission::clear refuses
        # because the mission is running
        if self.upload is not None or self.vehicle.mission.active:
            self._ack(channel, msg, mavlink.MAV_MISSION_ERROR)
            return
        self.items = []
        self.vehicle.mission.cleared()
        self._ack(channel, msg, mavlink.MAV_MISSION_ACCEPTED)
        log.info("mission cleared (MISSION_CLEAR_ALL from sysid %d)", msg.get_srcSystem())

    # -- download -----------------------------------------------------------------------------------------
    def handle_request_list(self, channel: Any, msg: Any) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != 0:
            if mission_type in self.others:
                self.others[mission_type].handle_request_list(channel, msg)
            else:  # GCS_MAVLINK::handle_mission_request_list: no protocol for the type -> UNSUPPORTED
                self._ack(channel, msg, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self.upload is not None:
            self._ack(channel, msg, mavlink.MAV_MISSION_DENIED)
            return
        self.send(channel, mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                                 self.item_count(), 0))

    def handle_request(self, channel: Any, msg: Any, is_int: bool) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != 0:
            if mission_type in self.others:
                self.others[mission_type].handle_request(channel, msg, is_int)
            else:
                self._ack(channel, msg, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if is_int and self.upload is not None:
            self._ack(channel, msg, mavlink.MAV_MISSION_DENIED)
            return
        if not 0 <= msg.seq < self.item_count():
            # MissionItemProtocol_Waypoints::get_item (both request kinds): "educate the GCS" with
            # MISSION_COUNT, then MAV_MISSION_ERROR
            self.send(channel, mavlink.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), self.item_count(), 0))
            self._ack(channel, msg, mavlink.MAV_MISSION_ERROR)
            return
        item = self.stored_item(msg.seq)
        # MissionItemProtocol_Waypoints::get_item: current = (cmd.id == mission.get_current_nav_cmd().index),
        # i.e. ArduPilot compares the item's MAV_CMD number with the seq of the running navigation command:
        # 0 everywhere until a mission has run (as in the reference recording), and afterwards 1 on whichever
        # items' command number happens to equal that seq. Mirrored as is; autocontinue always reads back 1.
        nav_index = self.vehicle.mission.nav_index
        current = 1 if nav_index is not None and item.command == nav_index else 0
        tgt_sys, tgt_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if is_int:
            self.send(channel, mavlink.MAVLink_mission_item_int_message(
                tgt_sys, tgt_comp, item.seq, item.frame, item.command, current, 1, item.param1,
                item.param2, item.param3, item.param4, *item.xy_int(), item.z, 0))
        else:
            if not self._warned_request:
                self._warned_request = True
                self.statustext(SEV_WARNING, "got MISSION_REQUEST; use MISSION_REQUEST_INT!")
            self.send(channel, mavlink.MAVLink_mission_item_message(
                tgt_sys, tgt_comp, item.seq, item.frame, item.command, current, 1, item.param1,
                item.param2, item.param3, item.param4, item.x, item.y, item.z, 0))

    def handle_set_current(self, channel: Any, msg: Any) -> None:
        if not self.vehicle.mission.set_current(int(msg.seq)):
            self.statustext(SEV_WARNING, f"Mission set current {msg.seq} failed")

    def handle_ack(self, channel: Any, msg: Any) -> None:
        """The client's final ACK of a download: nothing to do (ArduPilot keeps no download state)."""

    # -- timers -------------------------------------------------------------------------------------------
    def update(self) -> None:
        for other in self.others.values():
            other.update()
        up = self.upload
        if up is None:
            return
        if self.clock.elapsed(up.last_receive) > UPLOAD_TIMEOUT_S:
            log.warning("mission upload from sysid %d cancelled: no item for %.0f s (got %d of %d; %d stored)",
                        up.sysid, UPLOAD_TIMEOUT_S, up.next_seq, up.count, len(self.items))
            self._text(up.channel, SEV_WARNING, "Mission upload timeout")  # MissionItemProtocol_Waypoints::timeout
            self.send(up.channel, mavlink.MAVLink_mission_ack_message(up.sysid, up.compid,
                                                                      mavlink.MAV_MISSION_OPERATION_CANCELLED, 0))
            self.upload = None
            return
        if self.clock.elapsed(up.last_request) > REQUEST_RETRY_S:
            self._request(up)

    def forget_channel(self, channel: Any, why: str = "its link closed") -> None:
        """A client went away (or the vehicle rebooted): an upload it was running can no longer finish."""
        for other in self.others.values():
            other.forget_channel(channel)
        if self.upload is not None and self.upload.channel is channel:
            log.info("mission upload from sysid %d abandoned: %s", self.upload.sysid, why)
            self.upload = None


def convert_item(msg: Any, is_int: bool) -> tuple[WireItem | None, int]:
    """AP_Mission::mavlink_int_to_mission_cmd (after convert_MISSION_ITEM_to_MISSION_ITEM_INT for a
    MISSION_ITEM), kept as ArduCopter serves it back (mission.copter_storage.copter_stored): frame, position
    and altitude are checked only for commands stored with a location, as ArduPilot checks them."""
    command = int(msg.command)
    if is_int:
        x, y = int(msg.x), int(msg.y)
    else:
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
            return None, mavlink.MAV_MISSION_INVALID_PARAM5_X
        x, y = xy_to_int(command, msg.x, msg.y)  # DIGICAM/gimbal x, y are no lat/lon
    z = float(msg.z)
    if command in STORED_IN_LOCATION:
        if int(msg.frame) not in _ACCEPTED_FRAMES:
            return None, mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        if not check_latlng(x, y):
            return None, (mavlink.MAV_MISSION_INVALID_PARAM5_X if abs(x) > 90e7
                          else mavlink.MAV_MISSION_INVALID_PARAM6_Y)
        if not (math.isfinite(z) and abs(z) < LOCATION_ALT_MAX_M):
            return None, mavlink.MAV_MISSION_INVALID_PARAM7
    sent = WireItem.from_int(seq=int(msg.seq), frame=int(msg.frame), command=command, current=0,
                             autocontinue=int(msg.autocontinue), param1=float(msg.param1), param2=float(msg.param2),
                             param3=float(msg.param3), param4=float(msg.param4), x=x, y=y,
                             z=z if math.isfinite(z) else 0.0, mission_type=0)
    return copter_stored(sent), mavlink.MAV_MISSION_ACCEPTED


def log_summary(items: list[WireItem]) -> None:
    """Read the mission back through the mission model, so an operator sees what AUTO will fly."""
    try:
        parsed = wire_to_mission(items)
        log.info("mission: %d items in the mission model", len(parsed.items))
    except Exception as exc:  # noqa: BLE001 - the model is stricter than ArduPilot; report, keep the items
        log.warning("mission stored as uploaded, but the mission model does not accept it: %s", exc)
