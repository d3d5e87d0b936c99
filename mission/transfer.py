"""The MAVLink mission protocol, client side, as ArduPilot Copter speaks it (blocking, thread-friendly): upload,
download and clear (``MissionClient``), and whether a downloaded mission is the one uploaded.

Upload:   -> MISSION_COUNT; <- MISSION_REQUEST (ArduPilot) or MISSION_REQUEST_INT per seq;
          -> MISSION_ITEM_INT; ... <- MISSION_ACK (ACCEPTED or an error, reported by name).
Download: -> MISSION_REQUEST_LIST; <- MISSION_COUNT; -> MISSION_REQUEST_INT per seq; <- MISSION_ITEM_INT;
          -> MISSION_ACK ACCEPTED (ours, last).
Clear:    -> MISSION_CLEAR_ALL; <- MISSION_ACK.

Losses are handled the way the protocol intends: every wait has a per-item timeout, after which the last
message is sent again, all within an overall deadline. How many tries in a row may go unanswered adapts to the
link (:class:`AnswerRate`): at least ``retries`` + 1, and more while the vehicle keeps answering some of them, so
a lossy radio is asked on (within the deadline) while a vehicle that has gone silent is given up on as soon as
that silence is no longer explained by the losses seen so far. ArduPilot re-asks
for an item itself after 1 s and answers a duplicate item with INVALID_SEQUENCE, which is therefore not an
error mid-transfer. If the final ACK is lost, ArduPilot answers the repeated last item with ERROR (it is no
longer receiving): the outcome is then unknown, so the client downloads the mission and compares it with
what it sent; only an identical mission counts as success. A failed upload always raises.

Messages are built without the MAVLink 2 ``mission_type`` extension (its default, 0 = flight mission),
so MAVLink 1 and 2 dialect modules both work. What the connection must offer, the waits, resends and the
deadline are :mod:`mission.transfer_exchange`; this module holds the three transfers and the upload check.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence

from mission.copter_storage import STORED_FRAME, copter_stored
from mission.mavlink_items import WireItem, mission_to_wire, unexecuted_report, wire_to_mission
from mission.model import Mission, MissionSettings, Origin
from mission.transfer_exchange import (
    DEFAULT_DEADLINE_S,
    FALSE_GIVE_UP_P,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_TYPE_MISSION,
    AnswerRate,
    MissionExchange,
    MissionTransferError,
    ProgressCallback,
    Steps,
    mission_result_name,
)

__all__ = [
    "DEFAULT_DEADLINE_S", "FALSE_GIVE_UP_P", "MAV_MISSION_ACCEPTED", "MAV_MISSION_ERROR",
    "MAV_MISSION_INVALID_SEQUENCE", "MAV_MISSION_TYPE_MISSION", "AnswerRate", "MissionClient",
    "MissionTransferError", "ProgressCallback", "UploadInterrupted", "compare_uploaded", "mission_result_name",
]

logger = logging.getLogger(__name__)


class UploadInterrupted(MissionTransferError, KeyboardInterrupt):
    """An upload stopped by Ctrl-C: still a KeyboardInterrupt, with a message saying what the vehicle holds."""


def _incomplete_note(highest: int, count: int, result: int | None) -> str:
    """What a failed upload left on the vehicle, and what to do about it (appended to the error).

    ArduPilot (MissionItemProtocol::handle_mission_count) refuses a MISSION_COUNT with DENIED, NO_SPACE or an
    allocation error before touching its stored mission; once it accepts one it truncates that mission to
    the new count (MissionItemProtocol_Waypoints::truncate) and stores every item as it arrives, so a
    transfer that fails after that leaves a mixture: the new items received so far, old ones after them.
    """
    if count == 0:
        return ""
    if highest < 0 and result is not None:
        return " (refused at MISSION_COUNT: ArduPilot then keeps its stored mission unchanged)"
    how = ("; do not fly it in AUTO: upload the mission again, or run `mission clear` (MISSION_CLEAR_ALL)")
    if highest < 0:
        return (" (no item was asked for; if the vehicle received MISSION_COUNT, ArduPilot has truncated its "
                f"mission to {count} items, so its mission may now be incomplete{how})")
    return (f" (the vehicle's mission is now incomplete: ArduPilot truncated its stored mission to {count} items "
            f"on MISSION_COUNT and stored items as they arrived, {highest + 1} of {count} asked for{how})")


class MissionClient(MissionExchange):
    """Upload, download and clear the flight mission of one vehicle over a pymavlink connection.

    The parameters are :class:`mission.transfer_exchange.MissionExchange`'s (connection, ids, item timeout,
    retries, deadline, progress, adaptive), which carries the exchange itself.
    """

    # --- public API ---------------------------------------------------------------------------------

    def upload(self, mission: Mission, home: Origin | None = None, progress: ProgressCallback | None = None) -> None:
        """Upload a mission (seq 0 = home, then its items).

        :param mission: the mission; local items are anchored at its origin, else at ``home``
        :param home: the vehicle's home (needed for a local mission without origin)
        :param progress: progress callback for this transfer
        :raises MissionTransferError: refused (result named), timed out or not verifiable
        :raises mission.model.MissionError: the mission cannot be expressed as MAVLink items
        """
        self.upload_items(mission_to_wire(mission, home=home), progress=progress)

    def upload_items(self, items: Sequence[WireItem], progress: ProgressCallback | None = None) -> None:
        """Upload MAVLink items as they are (seq 0..n-1, seq 0 home).

        :param items: the items
        :param progress: progress callback for this transfer
        :raises MissionTransferError: refused (result named), timed out or not verifiable
        """
        self._run(self._upload_steps(items, progress))

    async def upload_items_async(self, items: Sequence[WireItem],
                                 progress: ProgressCallback | None = None) -> None:
        """:meth:`upload_items` on an asyncio connection (see :mod:`mission.transfer_exchange`)."""
        await self._run_async(self._upload_steps(items, progress))

    def _upload_steps(self, items: Sequence[WireItem], progress: ProgressCallback | None) -> Steps[None]:
        items = list(items)
        for index, item in enumerate(items):
            if item.seq != index:
                raise MissionTransferError(f"item {index} has seq {item.seq}; items must be numbered 0..n-1")
        report = progress or self.progress
        count = len(items)
        sent = [-1]  # the highest seq the vehicle asked for (so it has received MISSION_COUNT and truncated)
        self.last_upload_verified_by_download = False
        try:
            yield from self._upload_exchange(items, report, sent)
        except MissionTransferError as exc:
            raise MissionTransferError(f"{exc}{_incomplete_note(sent[0], count, exc.result)}", exc.result) from None
        except KeyboardInterrupt:
            raise UploadInterrupted(f"upload interrupted after {sent[0] + 1}/{count} items"
                                    f"{_incomplete_note(sent[0], count, None)}") from None

    def _upload_exchange(self, items: list[WireItem], report: ProgressCallback | None,
                         sent: list[int]) -> Steps[None]:
        """The upload's message exchange; ``sent[0]`` tracks the highest seq the vehicle asked for."""
        count = len(items)
        deadline = self._deadline(count)
        mav = self.conn.mav
        rate = self._rate
        rate.exchanges = count + 1

        def send_count() -> None:
            rate.sent()
            self._send(mav.mission_count_encode(self.target_system, self.target_component, count))

        def send_item(seq: int) -> None:
            rate.sent()
            self._send(items[seq].to_message(mav, self.target_system, self.target_component))

        resend: Callable[[], None] = send_count
        send_count()
        sent_final = count == 0
        highest = -1
        misses = 0
        while True:
            msg = yield from self._recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], deadline)
            if msg is None:
                if time.monotonic() >= deadline:
                    if sent_final:
                        return (yield from self._verify_or_fail(items, report, "the overall deadline passed waiting "
                                                                "for the final MISSION_ACK"))
                    raise MissionTransferError(f"upload failed: overall deadline of {self._deadline_s(count):.1f} s "
                                               f"passed after {highest + 1}/{count} items ({self._deadline_note()})")
                misses += 1
                if misses >= rate.allowed_misses():
                    if sent_final:
                        return (yield from self._verify_or_fail(items, report, "no MISSION_ACK after the last item"))
                    what = "MISSION_COUNT" if highest < 0 else f"item {highest}"
                    raise MissionTransferError(f"upload failed: no answer from the vehicle after {what}: silent for "
                                               f"{misses} tries of {self.item_timeout_s:g} s ({rate.describe()})")
                logger.debug("upload: no answer, sending again (%d/%d)", misses, rate.allowed_misses())
                resend()
                continue
            kind = msg.get_type()
            if kind == "MISSION_ACK":
                result = int(msg.type)
                if result == MAV_MISSION_ACCEPTED:
                    if sent_final:
                        if report:
                            report("upload", count, count)
                        return None
                    logger.debug("upload: ignoring an ACCEPTED ack before the last item (stale)")
                    continue
                if result == MAV_MISSION_INVALID_SEQUENCE and count > 0:
                    logger.debug("upload: vehicle answered a duplicate item with INVALID_SEQUENCE")
                    continue
                if result == MAV_MISSION_ERROR and sent_final and highest == count - 1:
                    return (yield from self._verify_or_fail(items, report, "the vehicle answered the repeated last "
                                                            "item with MAV_MISSION_ERROR (its ACK was probably lost)"))
                raise MissionTransferError(f"upload refused by the vehicle: {mission_result_name(result)} "
                                           f"after {highest + 1}/{count} items", result)
            seq = int(msg.seq)
            if not 0 <= seq < count:
                logger.warning("upload: vehicle asked for seq %d of a %d-item mission; ignored", seq, count)
                continue
            misses = 0
            sent[0] = max(sent[0], seq)  # asked for: the vehicle has accepted MISSION_COUNT (and truncated)
            send_item(seq)
            resend = lambda seq=seq: send_item(seq)  # noqa: E731 - the last thing sent is what to repeat
            if seq > highest:
                highest = seq
                if report:
                    report("upload", seq + 1, count)
            if seq == count - 1:
                sent_final = True

    def download(self, progress: ProgressCallback | None = None, settings: MissionSettings | None = None) -> Mission:
        """Download the vehicle's mission; seq 0 (home) becomes the mission origin.

        :param progress: progress callback for this transfer
        :param settings: mission settings to attach to the result
        :raises MissionTransferError: refused (result named) or timed out
        :raises mission.model.MissionError: the vehicle holds items this model does not support, or items that
            change the path in a way the supervisor cannot fly (named by seq and command)
        """
        return self._downloaded(self.download_items(progress=progress), settings)

    async def download_async(self, progress: ProgressCallback | None = None,
                             settings: MissionSettings | None = None) -> Mission:
        """:meth:`download` on an asyncio connection (see :mod:`mission.transfer_exchange`)."""
        return self._downloaded(await self.download_items_async(progress=progress), settings)

    def _downloaded(self, items: list[WireItem], settings: MissionSettings | None) -> Mission:
        mission = wire_to_mission(items, settings=settings)
        report = unexecuted_report(mission)
        if report:  # logged for whoever flies it (the daemon's journal); the CLI prints it as a note itself
            logger.info("download: %s", report)
        return mission

    def download_items(self, progress: ProgressCallback | None = None, phase: str = "download") -> list[WireItem]:
        """Download the vehicle's mission items as they are (seq 0 = home).

        :param progress: progress callback for this transfer
        :param phase: the phase name given to the progress callback
        :raises MissionTransferError: refused (result named) or timed out
        """
        return self._run(self._download_steps(progress, phase))

    async def download_items_async(self, progress: ProgressCallback | None = None,
                                   phase: str = "download") -> list[WireItem]:
        """:meth:`download_items` on an asyncio connection (see :mod:`mission.transfer_exchange`)."""
        return await self._run_async(self._download_steps(progress, phase))

    def _download_steps(self, progress: ProgressCallback | None, phase: str) -> Steps[list[WireItem]]:
        report = progress or self.progress
        mav = self.conn.mav
        deadline = self._deadline(0)
        rate = self._rate
        rate.exchanges = 1

        def send_list() -> None:
            rate.sent()
            self._send(mav.mission_request_list_encode(self.target_system, self.target_component))

        send_list()
        # ArduPilot answers MISSION_REQUEST_LIST with MISSION_COUNT or DENIED (an upload in progress), never ERROR:
        # an ERROR here answers an item repeated by an upload whose final ACK was lost (its verifying download)
        count = (yield from self._await(["MISSION_COUNT"], deadline, send_list, "MISSION_COUNT", lambda m: True,
                                        stale_results=frozenset({MAV_MISSION_ERROR}))).count
        deadline = max(deadline, time.monotonic() + self._deadline_s(count))
        rate.exchanges = count + 1
        items: list[WireItem] = []
        for seq in range(count):
            def send_request(seq: int = seq) -> None:
                rate.sent()
                self._send(mav.mission_request_int_encode(self.target_system, self.target_component, seq))

            send_request()
            msg = yield from self._await(["MISSION_ITEM_INT", "MISSION_ITEM"], deadline, send_request,
                                         f"item {seq}/{count}", lambda m, seq=seq: int(m.seq) == seq)
            items.append(WireItem.from_message(msg))
            if report:
                report(phase, seq + 1, count)
        self._send(mav.mission_ack_encode(self.target_system, self.target_component, MAV_MISSION_ACCEPTED))
        if count == 0 and report:
            report(phase, 0, 0)
        return items

    def clear(self, progress: ProgressCallback | None = None) -> None:
        """Delete the vehicle's mission (MISSION_CLEAR_ALL).

        :raises MissionTransferError: refused (result named) or timed out
        """
        self._run(self._clear_steps(progress))

    async def clear_async(self, progress: ProgressCallback | None = None) -> None:
        """:meth:`clear` on an asyncio connection (see :mod:`mission.transfer_exchange`)."""
        await self._run_async(self._clear_steps(progress))

    def _clear_steps(self, progress: ProgressCallback | None) -> Steps[None]:
        report = progress or self.progress
        mav = self.conn.mav
        rate = self._rate
        rate.exchanges = 1

        def send_clear() -> None:
            rate.sent()
            self._send(mav.mission_clear_all_encode(self.target_system, self.target_component))

        send_clear()
        ack = yield from self._await(["MISSION_ACK"], self._deadline(0), send_clear,
                                     "MISSION_ACK to MISSION_CLEAR_ALL", lambda m: True, acks_are_errors=False)
        if int(ack.type) != MAV_MISSION_ACCEPTED:
            why = ""
            if int(ack.type) == MAV_MISSION_ERROR:  # MissionItemProtocol::handle_mission_clear_all
                why = (" (ArduPilot refuses MISSION_CLEAR_ALL while it flies the mission in AUTO, AP_Mission::clear, "
                       "and while an upload is in progress: leave AUTO, or let the upload end, and clear again; "
                       "the mission is unchanged)")
            raise MissionTransferError(f"clear refused by the vehicle: {mission_result_name(ack.type)}{why}",
                                       int(ack.type))
        if report:
            report("clear", 1, 1)

    def _verify_or_fail(self, sent: Sequence[WireItem], report: ProgressCallback | None,
                        why: str) -> Steps[None]:
        logger.info("upload: %s; verifying by download", why)
        try:
            got = yield from self._download_steps(report, "verify")
        except MissionTransferError as exc:
            raise MissionTransferError(f"upload not confirmed: {why}, and the verifying download failed: {exc}",
                                       exc.result) from None
        problem = compare_uploaded(sent, got)
        if problem:
            raise MissionTransferError(f"upload failed: {why}, and the vehicle's mission differs: {problem}")
        self.last_upload_verified_by_download = True
        logger.info("upload: confirmed by download (%d items)", len(got))


def compare_uploaded(sent: Sequence[WireItem], got: Sequence[WireItem]) -> str | None:
    """Why a downloaded mission is not the uploaded one, or None if it is (home and yaw NaN/0 aside).

    An item matches when it comes back as sent or as ArduCopter stores it (:func:`copter_stored`: a waypoint
    keeps no acceptance radius, an RTL or DO item comes back in frame 0, holds in whole seconds, ...).

    :param sent: the items uploaded
    :param got: the items downloaded afterwards
    """
    if len(sent) != len(got):
        return f"{len(got)} items on the vehicle, {len(sent)} sent"
    for a, b in zip(sent[1:], got[1:], strict=True):
        problem = _item_difference(a, b)
        if problem and _item_difference(copter_stored(a), b) is not None:
            return problem
    return None


def _item_difference(a: WireItem, b: WireItem) -> str | None:
    if a.command != b.command or STORED_FRAME.get(a.frame, a.frame) != STORED_FRAME.get(b.frame, b.frame):
        return f"seq {a.seq}: command/frame {b.command}/{b.frame} on the vehicle, {a.command}/{a.frame} sent"
    if a.xy_int() != b.xy_int() or not _close(a.z, b.z):  # compared as sent and stored: int32
        return f"seq {a.seq}: position differs"
    for name in ("param1", "param2", "param3", "param4"):
        if not _close(getattr(a, name), getattr(b, name)):
            return f"seq {a.seq}: {name} {getattr(b, name)} on the vehicle, {getattr(a, name)} sent"
    return None


def _close(a: float, b: float) -> bool:
    a = 0.0 if math.isnan(a) else float(a)
    b = 0.0 if math.isnan(b) else float(b)
    return abs(a - b) <= 1e-4 * max(1.0, abs(a))
