"""Fence (mission_type 1) and rally points (2) as MissionItemProtocol_Fence / _Rally store and serve them.

Stored and read back as ArduPilot does, but they do not act on the flight (no breach checks in sim-bridge).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.endpoint.copter import SEV_INFO, SEV_WARNING
from sim_bridge.endpoint.geo import check_latlng
from sim_bridge.endpoint.mission_transfer import (
    REQUEST_RETRY_S,
    UPLOAD_TIMEOUT_S,
    Send,
    StatusText,
    TransferClock,
    Upload,
    item_refusal,
)

log = logging.getLogger("sim_bridge.endpoint")

MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY = 1, 2
CMD_FENCE_RETURN_POINT, CMD_FENCE_POLYGON_INCLUSION, CMD_FENCE_POLYGON_EXCLUSION = 5000, 5001, 5002
CMD_FENCE_CIRCLE_INCLUSION, CMD_FENCE_CIRCLE_EXCLUSION = 5003, 5004
CMD_RALLY_POINT = 5100
_FENCE_FRAMES = frozenset({0, 5, 3, 6, 10, 11})
_RALLY_FRAMES = frozenset({3, 6})
# AC_PolyFence_loader::max_items = MIN(255, fence storage / 8) and AP_Rally::get_rally_max = MIN(255, rally
# storage / 15): StorageManager's Copter layout gives 70 fence and 46 rally points on a 16 KiB board (the one
# MAX_ITEMS ~700 for the mission belongs to)
FENCE_MAX_ITEMS = 70
RALLY_MAX_ITEMS = 46


@dataclass
class GeoItem:
    """One stored fence item (AC_PolyFenceItem) or rally point (RallyLocation), in the form get_item reads back.

    :param command: MAV_CMD_NAV_FENCE_* or MAV_CMD_NAV_RALLY_POINT
    :param param1: vertex count (polygons) or radius (circles), 0 otherwise
    :param x: latitude, degE7
    :param y: longitude, degE7
    :param z: rally altitude above home (whole metres, int16); fence items read back 0
    """

    command: int
    param1: float
    x: int
    y: int
    z: float


class GeoItemProtocol:
    """MissionItemProtocol_Fence / MissionItemProtocol_Rally: upload, download and clear of one mission_type.

    Both use the base MissionItemProtocol state machine (one upload at a time per type, the uploader's
    sysid/compid only, MISSION_REQUEST per seq, re-asked after 1 s, cancelled after 8 s, NO_SPACE above
    max_items). They differ where ArduPilot's do:

    - fence: the items are collected apart (allocate_receive_resources) and written only when the last one
      arrives (complete -> AC_PolyFence_loader::write_fence, which validates the whole fence: polygons of >= 3
      vertices whose items all carry that count, positive circle radii, one return point, valid lat/lon;
      else "Fence validation failed" and MISSION_ACK ERROR, the old fence kept). A cancelled upload keeps the
      old fence. Frames 0/5/3/6/10/11; commands 5000-5004; param1 must be finite, a polygon's 0..255.
      Download: frame 0, z 0, param1 the vertex count or radius.
    - rally: MISSION_COUNT truncates the stored list, each item replaces or appends at once (AP_Rally),
      "Rally points received" at the end. Only MAV_CMD_NAV_RALLY_POINT (5100) in frame 3 or 6, altitude an
      int16 of metres. Download: frame 3.
    The fence is stored but does not act on the flight (no breach checks in sim-bridge).
    """

    def __init__(self, mission_type: int, send: Send, statustext: StatusText, clock: TransferClock) -> None:
        self.mission_type = mission_type
        self.fence = mission_type == MAV_MISSION_TYPE_FENCE
        self.name = "Fence" if self.fence else "Rally"
        self.max_items = FENCE_MAX_ITEMS if self.fence else RALLY_MAX_ITEMS
        self.send = send
        self.statustext = statustext
        self.clock = clock
        self.items: list[GeoItem] = []
        self.upload: Upload | None = None
        self._new_items: list[GeoItem | None] = []  # fence: the upload being collected

    def _ack(self, channel: Any, msg: Any, result: int) -> None:
        self.send(channel, mavlink.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                               result, self.mission_type))

    def _request(self, up: Upload) -> None:
        self.send(up.channel, mavlink.MAVLink_mission_request_message(up.sysid, up.compid, up.next_seq,
                                                                      self.mission_type))
        up.last_request = self.clock.stamp()

    def item_count(self) -> int:
        """MissionItemProtocol_Fence::item_count counts the upload being received; rally the stored list."""
        if self.fence and self.upload is not None:
            return len(self._new_items)
        return len(self.items)

    # -- upload ---------------------------------------------------------------------------------------------
    def handle_count(self, channel: Any, msg: Any) -> None:
        up = self.upload
        if up is not None and (msg.get_srcSystem() != up.sysid or msg.get_srcComponent() != up.compid):
            self._ack(channel, msg, mavlink.MAV_MISSION_DENIED)
            return
        if msg.count > self.max_items:
            self._ack(channel, msg, mavlink.MAV_MISSION_NO_SPACE)
            self.statustext(SEV_WARNING, f"Only {self.max_items} items are supported")
            return
        self.upload = None
        count = int(msg.count)
        if self.fence:
            self._new_items = [None] * count  # allocate_receive_resources; truncate does nothing
        else:
            del self.items[count:]  # AP_Rally::truncate
        if count == 0:
            self._complete(channel, msg)
            return
        now = self.clock.stamp()
        self.upload = Upload(channel, msg.get_srcSystem(), msg.get_srcComponent(), count, 0, now, now)
        log.info("%s upload of %d items from sysid %d started", self.name.lower(), count, msg.get_srcSystem())
        self._request(self.upload)

    def handle_item(self, channel: Any, msg: Any, is_int: bool) -> None:
        up = self.upload
        refusal = item_refusal(up, msg)
        if refusal is not None:
            self._ack(channel if up is None else up.channel, msg, refusal)
            return
        result = self._store(msg, is_int)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            log.info("%s upload aborted: item %d refused (MAV_MISSION_RESULT %d)", self.name.lower(), msg.seq,
                     result)
            self._ack(up.channel, msg, result)
            self.upload = None
            self._new_items = []
            return
        up.next_seq += 1
        up.last_receive = self.clock.stamp()
        if up.next_seq >= up.count:
            self.upload = None
            self._complete(up.channel, msg)
        else:
            self._request(up)

    def _store(self, msg: Any, is_int: bool) -> int:
        seq = int(msg.seq)
        count = self.item_count()
        if seq > count or (seq == count and (self.fence or count >= self.max_items)):
            return mavlink.MAV_MISSION_INVALID_SEQUENCE if self.fence else mavlink.MAV_MISSION_ERROR
        item, result = (self._convert_fence if self.fence else self._convert_rally)(msg, is_int)
        if item is None:
            return result
        if self.fence:
            self._new_items[seq] = item
        elif seq < count:
            self.items[seq] = item
        else:
            self.items.append(item)
        return mavlink.MAV_MISSION_ACCEPTED

    @staticmethod
    def _latlon(msg: Any, is_int: bool) -> tuple[int, int] | None:
        if is_int:
            return int(msg.x), int(msg.y)
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
            return None
        return int(round(msg.x * 1e7)), int(round(msg.y * 1e7))

    def _convert_fence(self, msg: Any, is_int: bool) -> tuple[GeoItem | None, int]:
        """MissionItemProtocol_Fence::convert_MISSION_ITEM_INT_to_AC_PolyFenceItem."""
        if int(msg.frame) not in _FENCE_FRAMES:
            return None, mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        p1 = float(msg.param1)
        if not math.isfinite(p1):
            return None, mavlink.MAV_MISSION_INVALID_PARAM1
        cmd = int(msg.command)
        if cmd in (CMD_FENCE_POLYGON_INCLUSION, CMD_FENCE_POLYGON_EXCLUSION):
            if not 0 <= p1 <= 255:
                return None, mavlink.MAV_MISSION_INVALID_PARAM1
            p1 = float(int(p1))
        elif cmd == CMD_FENCE_RETURN_POINT:
            p1 = 0.0
        elif cmd not in (CMD_FENCE_CIRCLE_INCLUSION, CMD_FENCE_CIRCLE_EXCLUSION):
            return None, mavlink.MAV_MISSION_UNSUPPORTED
        latlon = self._latlon(msg, is_int)
        if latlon is None:
            return None, mavlink.MAV_MISSION_INVALID_PARAM5_X
        return GeoItem(cmd, p1, latlon[0], latlon[1], 0.0), mavlink.MAV_MISSION_ACCEPTED

    def _convert_rally(self, msg: Any, is_int: bool) -> tuple[GeoItem | None, int]:
        """MissionItemProtocol_Rally::convert_MISSION_ITEM_INT_to_RallyLocation."""
        if int(msg.command) != CMD_RALLY_POINT:
            return None, mavlink.MAV_MISSION_UNSUPPORTED
        if int(msg.frame) not in _RALLY_FRAMES:
            return None, mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        latlon = self._latlon(msg, is_int)
        if latlon is None or abs(latlon[0]) > 90e7:
            return None, mavlink.MAV_MISSION_INVALID_PARAM5_X
        if abs(latlon[1]) > 180e7:
            return None, mavlink.MAV_MISSION_INVALID_PARAM6_Y
        z = float(msg.z)
        if z < -32768 or z > 32767:
            return None, mavlink.MAV_MISSION_INVALID_PARAM7
        alt = float(int(z)) if math.isfinite(z) else 0.0  # RallyLocation.alt is an int16 of metres
        return GeoItem(CMD_RALLY_POINT, 0.0, latlon[0], latlon[1], alt), mavlink.MAV_MISSION_ACCEPTED

    def _complete(self, channel: Any, msg: Any) -> None:
        """transfer_is_complete: complete() then MISSION_ACK with its result."""
        if self.fence:
            new = [i for i in self._new_items if i is not None]
            self._new_items = []
            if not self._validate_fence(new):
                self.statustext(SEV_WARNING, "Fence validation failed")
                self._ack(channel, msg, mavlink.MAV_MISSION_ERROR)
                return
            self.items = new
        else:
            self._text(channel, SEV_INFO, "Rally points received")
        self._ack(channel, msg, mavlink.MAV_MISSION_ACCEPTED)
        log.info("%s stored: %d items (from sysid %d)", self.name.lower(), len(self.items), msg.get_srcSystem())

    def _text(self, channel: Any, severity: int, text: str) -> None:
        self.send(channel, mavlink.MAVLink_statustext_message(severity, text.encode(), 0, 0))

    def _validate_fence(self, items: list[GeoItem]) -> bool:
        """AC_PolyFence_loader::validate_fence."""
        expecting, left, want = None, 0, 0
        seen_return = False
        for item in items:
            if item.command in (CMD_FENCE_POLYGON_INCLUSION, CMD_FENCE_POLYGON_EXCLUSION):
                n = int(item.param1)
                if n < 3:
                    self.statustext(SEV_WARNING, f"Invalid vertex count ({n})")
                    return False
                if left == 0:
                    left, want, expecting = n, n, item.command
                elif item.command != expecting:
                    self.statustext(SEV_WARNING,
                                    f"Received incorrect vertex type (want={expecting} got={item.command})")
                    return False
                elif n != want:
                    self.statustext(SEV_WARNING, f"Unexpected vertex count want={want} got={n}")
                    return False
                left -= 1
            elif left:
                self.statustext(SEV_WARNING, f"Received incorrect type (want={expecting} got={item.command})")
                return False
            elif item.command in (CMD_FENCE_CIRCLE_INCLUSION, CMD_FENCE_CIRCLE_EXCLUSION):
                if not item.param1 > 0:
                    self.statustext(SEV_WARNING, "Non-positive circle radius")
                    return False
            elif item.command == CMD_FENCE_RETURN_POINT:
                if seen_return:
                    self.statustext(SEV_WARNING, "Multiple return points")
                    return False
                seen_return = True
            if not check_latlng(item.x, item.y):
                self.statustext(SEV_WARNING, "Bad lat or lon")
                return False
        if left:
            self.statustext(SEV_INFO, "Incorrect item count")
            return False
        return True

    def handle_clear_all(self, channel: Any, msg: Any) -> None:
        """MissionItemProtocol::handle_mission_clear_all: ERROR while receiving, else cleared."""
        if self.upload is not None:
            self._ack(channel, msg, mavlink.MAV_MISSION_ERROR)
            return
        self.items = []
        self._ack(channel, msg, mavlink.MAV_MISSION_ACCEPTED)
        log.info("%s cleared (MISSION_CLEAR_ALL from sysid %d)", self.name.lower(), msg.get_srcSystem())

    # -- download -------------------------------------------------------------------------------------------
    def handle_request_list(self, channel: Any, msg: Any) -> None:
        if self.upload is not None:
            self._ack(channel, msg, mavlink.MAV_MISSION_DENIED)
            return
        self.send(channel, mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                                 self.item_count(), self.mission_type))

    def handle_request(self, channel: Any, msg: Any, is_int: bool) -> None:
        """get_item: a seq beyond the stored items -> MISSION_ACK INVALID_SEQUENCE (no MISSION_COUNT here)."""
        if is_int and self.upload is not None:
            self._ack(channel, msg, mavlink.MAV_MISSION_DENIED)
            return
        if not 0 <= msg.seq < len(self.items):
            self._ack(channel, msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = self.items[msg.seq]
        frame = mavlink.MAV_FRAME_GLOBAL if self.fence else mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
        tgt_sys, tgt_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if is_int:
            self.send(channel, mavlink.MAVLink_mission_item_int_message(
                tgt_sys, tgt_comp, msg.seq, frame, item.command, 0, 0, item.param1, 0.0, 0.0, 0.0, item.x, item.y,
                item.z, self.mission_type))
        else:
            self.send(channel, mavlink.MAVLink_mission_item_message(
                tgt_sys, tgt_comp, msg.seq, frame, item.command, 0, 0, item.param1, 0.0, 0.0, 0.0, item.x * 1e-7,
                item.y * 1e-7, item.z, self.mission_type))

    # -- timers -----------------------------------------------------------------------------------------------
    def update(self) -> None:
        up = self.upload
        if up is None:
            return
        if self.clock.elapsed(up.last_receive) > UPLOAD_TIMEOUT_S:
            log.warning("%s upload from sysid %d cancelled: no item for %.0f s", self.name.lower(), up.sysid,
                        UPLOAD_TIMEOUT_S)
            self._text(up.channel, SEV_WARNING, f"{self.name} upload timeout")
            self.send(up.channel, mavlink.MAVLink_mission_ack_message(up.sysid, up.compid,
                                                                      mavlink.MAV_MISSION_OPERATION_CANCELLED,
                                                                      self.mission_type))
            self.upload = None
            self._new_items = []
            return
        if self.clock.elapsed(up.last_request) > REQUEST_RETRY_S:
            self._request(up)

    def forget_channel(self, channel: Any) -> None:
        if self.upload is not None and self.upload.channel is channel:
            self.upload = None
            self._new_items = []
