"""MAVLink routing between the endpoint's links, as ArduPilot 4.6 does it (GCS_MAVLink/MAVLink_routing.cpp).

ArduPilot learns, from every message it receives, on which link each (sysid, compid) can be heard
(``MAVLink_routing::learn_route``), and ``MAVLink_routing::check_and_forward`` then decides, for each received
message, which other links get a copy (the frame as received: sender, sequence number and all) and whether
the autopilot itself acts on it. The rules, read from the 4.6 source:

- a message from our own (sysid, compid) is our echo: neither acted on nor forwarded, no route learned;
- no route is learned for sysid 0, for ourselves, nor for (our sysid, compid 0); at most ``MAX_ROUTES`` (20,
  ``MAVLINK_MAX_ROUTES``) routes, the first ones heard (ArduPilot never forgets one; links here come and go,
  so the routes of a link are forgotten with the link);
- RADIO (166) and RADIO_STATUS (109) are never forwarded (acted on);
- HEARTBEAT goes to every active link (one that has received MAVLink) except the one it came in on and any
  link where that (sysid, compid) was heard (``handle_heartbeat``); it is acted on;
- any other message: targets read from its ``target_system`` / ``target_component`` fields (-1 without);
  system 0 or none and component 0 or none are broadcasts. For our system and compid 1 exactly: acted on,
  not forwarded. Otherwise a copy goes, once per link and never back to the link it came in on, to each
  link with a route that matches: every route for a broadcast system; for our system, routes of that
  component (every component of ours for a component broadcast); for another system, every route of that
  system whatever its component. It is acted on when for all systems, or for our system and either for
  the autopilot / all components or not forwarded anywhere (``(!forwarded && match_system) ||
  broadcast_system``: a message for a component of ours that was never heard is the autopilot's).

A copy counts as forwarded even when the link's buffer had no room for it (ArduPilot's txspace check): the
send path of the link drops and counts it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

log = logging.getLogger("sim_bridge.endpoint")

MAX_ROUTES = 20  # MAVLINK_MAX_ROUTES (MAVLink_routing.h)
AUTOPILOT_COMPID = 1  # our component id (mavlink_system.compid)
NEVER_FORWARDED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})

L = TypeVar("L")  # a link: compared by identity only


@dataclass
class Route(Generic[L]):
    """(sysid, compid) heard on ``link``; ``mavtype`` from its HEARTBEAT (0 until one is heard)."""

    sysid: int
    compid: int
    link: L
    mavtype: int = 0


@dataclass
class Decision(Generic[L]):
    """What to do with one received message: act on it ourselves, and the links that get a copy."""

    process_locally: bool
    forward_to: list[L]


def targets(msg: Any) -> tuple[int, int]:
    """(target_system, target_component) of a message, -1 for a field it does not have
    (``MAVLink_routing::get_targets``)."""
    fields = msg.fieldnames
    system = int(msg.target_system) if "target_system" in fields else -1
    component = int(msg.target_component) if "target_component" in fields else -1
    return system, component


class Router(Generic[L]):
    """The routing table and ``check_and_forward``'s decision (no I/O: the server sends the copies).

    :param max_routes: routes kept (later ones are not learned while the table is full)
    """

    def __init__(self, max_routes: int = MAX_ROUTES) -> None:
        if max_routes < 1:
            raise ValueError(f"max_routes must be >= 1, got {max_routes!r}")
        self.max_routes = int(max_routes)
        self.routes: list[Route[L]] = []
        self._full_warned = False

    def forget_link(self, link: L) -> None:
        """Drop every route learned on ``link`` (it disconnected)."""
        self.routes = [r for r in self.routes if r.link is not link]
        if len(self.routes) < self.max_routes:
            self._full_warned = False

    def learn(self, link: L, msg: Any, own_sysid: int) -> None:
        """``learn_route``: remember that the sender of ``msg`` is reachable over ``link``."""
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if sysid == 0 or (sysid == own_sysid and compid in (AUTOPILOT_COMPID, mavlink.MAV_COMP_ID_ALL)):
            return
        is_heartbeat = msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT
        for r in self.routes:
            if r.sysid == sysid and r.compid == compid and r.link is link:
                if r.mavtype == 0 and is_heartbeat:
                    r.mavtype = int(msg.type)
                return
        if len(self.routes) >= self.max_routes:
            if not self._full_warned:
                log.warning("routing table full (%d routes): sysid %d compid %d is not learned", self.max_routes,
                            sysid, compid)
                self._full_warned = True
            return
        self.routes.append(Route(sysid, compid, link, int(msg.type) if is_heartbeat else 0))

    def check_and_forward(self, in_link: L, msg: Any, own_sysid: int, active_links: list[L]) -> Decision[L]:
        """The decision for ``msg`` received on ``in_link`` (routes are learned from it first).

        :param own_sysid: SYSID_THISMAV
        :param active_links: the links that have received MAVLink (HEARTBEATs go to these)
        """
        if msg.get_srcSystem() == own_sysid and msg.get_srcComponent() == AUTOPILOT_COMPID:
            return Decision(False, [])  # our own messages echoed back
        self.learn(in_link, msg, own_sysid)
        msg_id = msg.get_msgId()
        if msg_id in NEVER_FORWARDED:
            return Decision(True, [])
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return Decision(True, self._heartbeat_links(in_link, msg, active_links))
        target_system, target_component = targets(msg)
        broadcast_system = target_system in (0, -1)
        broadcast_component = target_component in (0, -1)
        match_system = broadcast_system or target_system == own_sysid
        match_component = match_system and (broadcast_component or target_component == AUTOPILOT_COMPID)
        if match_system and match_component and not broadcast_system and not broadcast_component:
            return Decision(True, [])  # it can only be for us
        out: list[L] = []
        for r in self.routes:
            if not (broadcast_system or (target_system == r.sysid and (
                    broadcast_component or target_component == r.compid or not match_system))):
                continue
            if r.link is in_link or any(link is r.link for link in out):
                continue
            out.append(r.link)
        process = (match_system and match_component) or (not out and match_system) or broadcast_system
        return Decision(process, out)

    def _heartbeat_links(self, in_link: L, msg: Any, active_links: list[L]) -> list[L]:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        sources = [r.link for r in self.routes if r.sysid == sysid and r.compid == compid]
        return [link for link in active_links
                if link is not in_link and not any(link is s for s in sources)]
