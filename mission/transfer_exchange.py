"""The mission protocol's retry and deadline engine: one mission message exchange with a vehicle (send, wait one
item timeout, send again while the silence is explained by losses, all within a deadline), and its errors.

A transfer is written once, as steps (a generator) that send and then yield what they wait for, ``(types,
timeout_s)``, and are sent back the message or None; a driver does the waiting on one of two connections:

* blocking (``_run``): pymavlink's ``mav`` encoder (``conn.mav.send(msg)``, ``conn.mav.srcSystem``) and
  ``recv_match(type=[...], blocking=True, timeout=s)``, e.g. ``mavutil.mavlink_connection(...)``;
* asyncio (``_run_async``): the same ``mav`` and ``async recv(types, timeout_s)`` returning the next message of
  those types or None (the daemon's ``supervisor.vehicle.MissionConnection``): no thread, and cancelling the
  awaiting task ends the transfer at once.

The client must be the only reader of that connection's mission messages while it runs.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Generator
from typing import Any, TypeVar

logger = logging.getLogger("mission.transfer")  # the client's logger (MissionClient lives there): one to configure

#: progress(phase, done, total): phase is "upload", "download", "verify" or "clear"
ProgressCallback = Callable[[str, int, int], None]

#: Default overall deadline of one transfer (s): this plus 1 s per item. A lossy radio needs time (at 40 % loss
#: each way a request is answered once in three tries); a silent vehicle is given up on long before, by the
#: silence rule (AnswerRate), so the deadline costs nothing when the vehicle is gone.
DEFAULT_DEADLINE_S = 60.0
#: Chance (per transfer) of giving up on a vehicle that still answers, only because its answers were lost in a row
#: at the rate seen so far: what AnswerRate.allowed_misses sizes the tolerated silence by.
FALSE_GIVE_UP_P = 0.01

#: What a transfer's steps wait for: (message types, at most this many seconds); they are sent the message or None.
Wait = tuple[list[str], float]
_T = TypeVar("_T")
#: A transfer written as steps (see the module docstring), returning ``_T``.
Steps = Generator[Wait, Any, _T]

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_TYPE_MISSION = 0


def mission_result_name(result: int) -> str:
    """Name of a MAV_MISSION_RESULT value, e.g. 14 -> ``MAV_MISSION_DENIED``."""
    try:
        from pymavlink.dialects.v20 import common

        entry = common.enums["MAV_MISSION_RESULT"].get(int(result))
        if entry is not None and not entry.name.endswith("ENUM_END"):
            return entry.name
    except Exception:  # pragma: no cover - dialect missing
        pass
    return f"MAV_MISSION_RESULT {int(result)}"


class MissionTransferError(RuntimeError):
    """A mission transfer that failed; ``result`` is the vehicle's MAV_MISSION_RESULT if it sent one.

    :param message: what failed, in one line
    :param result: the MISSION_ACK type that caused it, or None (timeout, mismatch)
    """

    def __init__(self, message: str, result: int | None = None) -> None:
        super().__init__(message)
        self.result = result
        self.result_name = mission_result_name(result) if result is not None else None


class AnswerRate:
    """How often the vehicle answers within one item timeout on a connection: sizes how long a silence means
    "gone" rather than "lost in the radio".

    A try is one send of a message that awaits an answer (first send or resend); it is answered when any mission
    message from the vehicle to us arrives before the next try (the awaited one, a re-ask, an INVALID_SEQUENCE).
    One client keeps one for its connection, across transfers.

    :param min_misses: unanswered tries in a row always tolerated (``retries`` + 1): all there is to go on before
        the vehicle has answered anything, and what a clean link gets
    :param exchanges: how many request/answer exchanges the transfer has (items + 1)
    :param adaptive: False always allows ``min_misses`` (a fixed retry count, for comparison)
    """

    def __init__(self, min_misses: int, exchanges: int = 1, adaptive: bool = True) -> None:
        self.adaptive = adaptive
        self.min_misses = max(1, int(min_misses))
        self.exchanges = max(1, int(exchanges))
        self.tries = 0
        self.answered = 0
        self._tries_answered_of = 0  # tries up to the last answered one: the run of silence since is not counted
        self._waiting = False

    def sent(self) -> None:
        """A try went out."""
        self.tries += 1
        self._waiting = True

    def heard(self) -> None:
        """A mission message from the vehicle arrived."""
        if self._waiting:
            self.answered += 1
            self._tries_answered_of = self.tries
            self._waiting = False

    @property
    def rate(self) -> float | None:
        """Fraction of tries answered up to the last answer, counted as if two more had gone unanswered, or None
        before any answer. The two are a pessimistic prior: early in a transfer a few lucky answers would
        otherwise promise a clean link and allow too short a silence (seen at 30 % loss). The silence since the
        last answer is left out: counting it would make a vehicle that has gone quiet look like a lossier link,
        and be waited for ever longer."""
        if self.answered == 0:
            return None
        return self.answered / (self._tries_answered_of + 2)

    def allowed_misses(self) -> int:
        """Unanswered tries in a row after which the vehicle counts as silent: the run length that, at the answer
        rate seen so far, happens by chance in fewer than FALSE_GIVE_UP_P of transfers (never fewer than
        ``min_misses``). At 20 % loss each way (64 % answered) that is 7 tries for a 7-item mission, 11 for
        700; at 40 % (36 % answered) 15 and 25; more early in a transfer, while few answers are known."""
        rate = self.rate
        if rate is None or rate >= 1.0 or not self.adaptive:
            return self.min_misses
        needed = math.log(FALSE_GIVE_UP_P / self.exchanges) / math.log(1.0 - rate)
        return max(self.min_misses, math.ceil(needed))

    def describe(self) -> str:
        """For error messages: what the vehicle answered."""
        if self.answered == 0:
            return "it answered none of them"
        return f"it had answered {self.answered} of {self._tries_answered_of} tries before"


class MissionExchange:
    """The message exchange under :class:`mission.transfer.MissionClient`: sends, the per-item wait, resends and
    the deadline, on one connection to one vehicle.

    :param conn: a pymavlink connection (see the module docstring for what it must offer)
    :param target_system: the vehicle's system id
    :param target_component: the autopilot's component id (1 for ArduPilot)
    :param item_timeout_s: how long (s) to wait for each answer before sending again; > 0
    :param retries: how many times in a row a message is at least sent again before the vehicle counts as silent;
        more while it still answers some tries (:class:`AnswerRate`); >= 0
    :param deadline_s: overall limit (s) for one transfer; None = DEFAULT_DEADLINE_S (60 s) + 1 s per item
    :param progress: default progress callback for every transfer
    :param adaptive: False gives up after ``retries`` + 1 unanswered tries in a row whatever the link has shown
        (the client before issue 17; kept as the baseline of ``mission.tools.bench --loss``)
    """

    def __init__(self, conn: object, target_system: int = 1, target_component: int = 1,
                 item_timeout_s: float = 1.5, retries: int = 5, deadline_s: float | None = None,
                 progress: ProgressCallback | None = None, adaptive: bool = True) -> None:
        if not (math.isfinite(item_timeout_s) and item_timeout_s > 0):
            raise ValueError(f"item_timeout_s must be > 0, got {item_timeout_s}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        if deadline_s is not None and not deadline_s > 0:
            raise ValueError(f"deadline_s must be > 0 or None, got {deadline_s}")
        self.conn = conn
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.item_timeout_s = float(item_timeout_s)
        self.retries = int(retries)
        self.deadline_s = deadline_s
        self.progress = progress
        #: True when the last upload's final ACK was lost and success was established by downloading
        self.last_upload_verified_by_download = False
        #: how the vehicle has answered on this connection, kept across transfers (the same link: a verifying
        #: download after an upload starts with what the upload learnt)
        self._rate = AnswerRate(self.retries + 1, 1, adaptive=adaptive)

    def _send(self, msg: object) -> None:
        try:
            self.conn.mav.send(msg)
        except OSError as exc:  # e.g. a TCP peer that closed the connection
            raise MissionTransferError(f"link lost: {exc.strerror or exc}") from None

    def _deadline_s(self, count: int) -> float:
        return self.deadline_s if self.deadline_s is not None else DEFAULT_DEADLINE_S + 1.0 * count

    def _deadline_note(self) -> str:
        """Why the deadline was reached, for its error: a vehicle that still answered sits behind a lossy link."""
        rate = self._rate
        if rate.answered == 0:
            return "the vehicle answered none of the tries"
        return (f"the vehicle still answered, {rate.answered} of {rate.tries} tries: a lossy link; allow more time "
                "with --deadline S")

    def _deadline(self, count: int) -> float:
        return time.monotonic() + self._deadline_s(count)

    def _is_for_us(self, msg: object) -> bool:
        if msg.get_srcSystem() != self.target_system:
            return False
        if self.target_component and msg.get_srcComponent() != self.target_component:
            return False
        own = getattr(self.conn.mav, "srcSystem", 0)
        target = getattr(msg, "target_system", 0)
        if target not in (0, own):
            return False
        return int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)) == MAV_MISSION_TYPE_MISSION

    def _recv(self, types: list[str], deadline: float) -> Steps[Any]:
        """The next mission message of these types from the vehicle within one item timeout, or None."""
        wait_until = min(deadline, time.monotonic() + self.item_timeout_s)
        while True:
            remaining = wait_until - time.monotonic()
            if remaining <= 0:
                return None
            msg = yield types, remaining
            if msg is None:
                continue
            if self._is_for_us(msg):
                self._rate.heard()
                return msg

    def _await(self, types: list[str], deadline: float, resend: Callable[[], None], what: str,
               accept: Callable[[object], bool], acks_are_errors: bool = True,
               stale_results: frozenset[int] = frozenset()) -> Steps[Any]:
        """Wait for a matching message, sending again on each item timeout; raise on errors and timeouts.

        :param stale_results: MISSION_ACK results that cannot answer what was sent, skipped like a stale ACCEPTED
        """
        misses = 0
        wanted = list(types) + (["MISSION_ACK"] if acks_are_errors and "MISSION_ACK" not in types else [])
        rate = self._rate
        while True:
            msg = yield from self._recv(wanted, deadline)
            if msg is None:
                if time.monotonic() >= deadline:
                    raise MissionTransferError(f"timed out waiting for {what}: the overall deadline passed "
                                               f"({self._deadline_note()})")
                misses += 1
                if misses >= rate.allowed_misses():
                    raise MissionTransferError(f"no answer from the vehicle waiting for {what}: silent for {misses} "
                                               f"tries of {self.item_timeout_s:g} s ({rate.describe()})")
                resend()
                continue
            if msg.get_type() == "MISSION_ACK" and "MISSION_ACK" not in types:
                result = int(msg.type)
                if result == MAV_MISSION_ACCEPTED or result in stale_results:
                    logger.debug("ignoring a stale %s while waiting for %s", mission_result_name(result), what)
                    continue  # an ack of an earlier transfer
                raise MissionTransferError(f"the vehicle refused ({mission_result_name(result)}) while we waited "
                                           f"for {what}", result)
            if accept(msg):
                return msg

    # --- drivers: where the steps' waits happen -----------------------------------------------------------------

    def _run(self, steps: Steps[_T]) -> _T:
        """Run a transfer's steps on a blocking connection (``recv_match``). What interrupts a wait (Ctrl-C, a lost
        link) is raised where the steps wait, so they can say what the vehicle holds."""
        try:
            wait = next(steps)
            while True:
                thrown: BaseException | None = None
                try:
                    msg = self.conn.recv_match(type=wait[0], blocking=True, timeout=wait[1])
                except OSError as exc:  # the socket or serial port went away under us
                    thrown = _link_lost(exc)
                except BaseException as exc:  # noqa: B036 - KeyboardInterrupt: raised inside the steps
                    thrown = exc
                wait = steps.send(msg) if thrown is None else steps.throw(thrown)
        except StopIteration as done:
            return done.value

    async def _run_async(self, steps: Steps[_T]) -> _T:
        """Run a transfer's steps on an asyncio connection (``await conn.recv(types, timeout_s)``); cancelling the
        awaiting task raises CancelledError where the steps wait, and nothing more is sent."""
        try:
            wait = next(steps)
            while True:
                thrown: BaseException | None = None
                try:
                    msg = await self.conn.recv(wait[0], wait[1])
                except OSError as exc:
                    thrown = _link_lost(exc)
                except BaseException as exc:  # noqa: B036 - CancelledError: raised inside the steps
                    thrown = exc
                wait = steps.send(msg) if thrown is None else steps.throw(thrown)
        except StopIteration as done:
            return done.value


def _link_lost(exc: OSError) -> MissionTransferError:
    error = MissionTransferError(f"link lost: {exc.strerror or exc}")
    error.__suppress_context__ = True
    return error
