"""A tiny in-memory MAVLink vehicle for unit tests of mission transfer: no sockets, no process.

A subclass answers each message the client sends in ``on_message``, through ``self.vehicle`` (a MAVLink
encoder speaking as system 1, component 1); ``recv_match`` hands the client what it answered, as pymavlink's
connection would, and ``recv`` the same to the client's asyncio driver.
"""

from __future__ import annotations

import asyncio
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class _Buffer:
    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes) -> None:
        self.data += data


class InMemoryVehicle:
    """The connection object a MissionClient is given: ``mav`` encodes as our GCS (255/190), ``write`` decodes
    what the client sends and passes each message to ``on_message``."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(self, srcSystem=255, srcComponent=190)
        self._parse = mavlink.MAVLink(None)
        self._out = _Buffer()
        self.vehicle = mavlink.MAVLink(self._out, srcSystem=1, srcComponent=1)
        self._from_vehicle = mavlink.MAVLink(None)

    def on_message(self, msg: Any) -> None:
        """Answer one message from the client (a subclass's job)."""

    def write(self, data: bytes) -> None:
        for msg in self._parse.parse_buffer(bytes(data)) or []:
            self.on_message(msg)

    def recv_match(self, type: list[str], blocking: bool, timeout: float) -> object | None:  # noqa: A002
        data, self._out.data = bytes(self._out.data), bytearray()
        for msg in self._from_vehicle.parse_buffer(data) or []:
            if msg.get_type() in type:
                return msg
        return None

    async def recv(self, types: list[str], timeout_s: float) -> object | None:
        await asyncio.sleep(0)  # a real wait hands the loop over
        return self.recv_match(type=types, blocking=True, timeout=timeout_s)

    def close(self) -> None:
        pass
