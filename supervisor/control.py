"""The local control socket: a Unix domain stream socket (mode 0660), one JSON request per line.

Requests ``{"cmd": "status" | "fly" | "abort" | "land", ...}``; answers ``{"ok": true, ...}`` or
``{"ok": false, "error": "..."}``. The client side (``request``) is what `supervisor status|fly|abort|land`
use; it is plain blocking sockets (the CLI is not the daemon).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import socket
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

log = logging.getLogger("supervisor.control")

Handler = Callable[[dict[str, Any]], Awaitable[dict[str, Any]]]
#: A request line longer than this is refused before it is parsed (the longest real one is ~60 bytes).
MAX_REQUEST_BYTES = 4096
#: Deepest nesting of JSON arrays/objects a request may have, checked by a scan before parsing: Python's JSON
#: parser recurses once per level, so 3 KB of ``[`` would otherwise end in a RecursionError.
MAX_REQUEST_DEPTH = 4
#: How often (s) at most the server logs a summary of the clients it dropped (idle, oversized, gone).
DROP_SUMMARY_PERIOD_S = 60.0
#: The daemon's requests: each command and the fields it takes, with their JSON types (a bool must be a JSON
#: true/false, not "yes please"). Anything else is refused by name; a server built without it passes all.
REQUESTS: dict[str, dict[str, type]] = {
    "status": {},
    "fly": {"no_policy": bool},
    "abort": {"reason": str},
    "land": {},
}
_JSON_TYPE_NAMES = {bool: "true or false", str: "a string", int: "an integer", float: "a number"}


class RequestError(ValueError):
    """A request that is not one the server takes; the message says why, in one line."""


def json_depth_exceeds(data: bytes, limit: int) -> bool:
    """True when the JSON text nests arrays/objects deeper than ``limit`` (brackets inside strings not counted).

    A linear scan, so a hostile line costs microseconds instead of a recursion in the parser.
    """
    depth = 0
    in_string = escaped = False
    for byte in data:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:  # quote
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):  # [ {
            depth += 1
            if depth > limit:
                return True
        elif byte in (0x5D, 0x7D):  # ] }
            depth -= 1
    return False


def check_request(request: Any, requests: dict[str, dict[str, type]] | None = REQUESTS) -> dict[str, Any]:
    """``request`` if it is a request the server takes, else a RequestError naming what is wrong.

    :param request: the parsed JSON value
    :param requests: the commands and their typed fields; None checks only the ``cmd`` string
    """
    if not isinstance(request, dict) or not isinstance(request.get("cmd"), str):
        raise RequestError('expected a JSON object with a "cmd" string')
    if requests is None:
        return request
    cmd = request["cmd"]
    if cmd not in requests:
        raise RequestError(f"unknown command {cmd[:40]!r} (expected {', '.join(requests)})")
    fields = requests[cmd]
    for key, value in request.items():
        if key == "cmd":
            continue
        if key not in fields:
            takes = f"it takes {', '.join(fields)}" if fields else "it takes no fields"
            raise RequestError(f"{cmd}: unknown field {key[:40]!r} ({takes})")
        wanted = fields[key]
        # bool is an int in Python and an int is no bool: compare the JSON types exactly
        if type(value) is not wanted and not (wanted is float and type(value) is int):
            raise RequestError(f"{cmd}: {key} must be {_JSON_TYPE_NAMES.get(wanted, wanted.__name__)}, got "
                               f"{json.dumps(value)[:40]}")
    return request


class ControlError(RuntimeError):
    """The control socket could not be reached or answered with an error."""


class ControlServer:
    """:param path: the socket file (its directory is created; a stale socket file is replaced).
    :param handler: ``async handler(request) -> reply``; exceptions become ``{"ok": false}`` replies.
    :param requests: the commands and typed fields to accept (:data:`REQUESTS` for the daemon); None passes any
        object with a "cmd" string to the handler
    :param idle_timeout_s: a client that sends no complete line within this long is dropped"""

    def __init__(self, path: str | Path, handler: Handler, requests: dict[str, dict[str, type]] | None = None,
                 idle_timeout_s: float = 5.0) -> None:
        self.path = Path(path)
        self.handler = handler
        self.requests = requests
        self.idle_timeout_s = idle_timeout_s
        self._server: asyncio.AbstractServer | None = None
        #: clients dropped (idle, gone) since the last summary line, and when that line was logged
        self.dropped = 0
        self._dropped_since_summary = 0
        self._last_summary = -math.inf

    async def start(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists() or self.path.is_symlink():
            if not self.path.is_socket():
                raise ControlError(f"{self.path}: exists and is not a socket; refusing to replace it")
            if _socket_alive(self.path):
                raise ControlError(f"{self.path}: another supervisor is already listening there")
            self.path.unlink()
        old_umask = os.umask(0o117)  # the socket is born 0660: no window with wider permissions
        try:
            self._server = await asyncio.start_unix_server(self._serve, path=str(self.path),
                                                           limit=MAX_REQUEST_BYTES)
        finally:
            os.umask(old_umask)
        os.chmod(self.path, 0o660)
        log.info("control socket %s (mode 0660)", self.path)

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass

    async def _read_line(self, reader: asyncio.StreamReader) -> bytes:
        """One request line, at most MAX_REQUEST_BYTES (RequestError beyond), EOF ending it as a newline would."""
        try:
            async with asyncio.timeout(self.idle_timeout_s):
                return await reader.readuntil(b"\n")
        except asyncio.IncompleteReadError as exc:
            return exc.partial
        except asyncio.LimitOverrunError:
            raise RequestError(f"request longer than {MAX_REQUEST_BYTES} bytes") from None

    def _parse(self, line: bytes) -> dict[str, Any]:
        if len(line) > MAX_REQUEST_BYTES:
            raise RequestError(f"request longer than {MAX_REQUEST_BYTES} bytes")
        if json_depth_exceeds(line, MAX_REQUEST_DEPTH):
            raise RequestError(f"JSON nested deeper than {MAX_REQUEST_DEPTH} levels")
        try:
            request = json.loads(line.decode("utf-8") or "null")
        except UnicodeDecodeError:
            raise RequestError("not UTF-8") from None
        except ValueError as exc:
            raise RequestError(f"not JSON: {str(exc).splitlines()[0]}") from None
        return check_request(request, self.requests)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            try:
                reply = await self._reply(await self._read_line(reader))
            except RequestError as exc:  # longer than MAX_REQUEST_BYTES
                reply = {"ok": False, "error": f"bad request: {exc}"}
            writer.write((json.dumps(reply) + "\n").encode("utf-8"))
            await writer.drain()
        except (TimeoutError, ConnectionError) as exc:  # idle, or gone before its answer: nobody to tell
            self._note_dropped(exc)
        finally:
            writer.close()

    async def _reply(self, line: bytes) -> dict[str, Any]:
        """The answer to one request line: the handler's, or ``{"ok": false}`` naming what was wrong."""
        try:
            return await self.handler(self._parse(line))
        except RequestError as exc:
            return {"ok": False, "error": f"bad request: {exc}"}
        except Exception as exc:  # the handler's own failure (a TimeoutError of a command included)
            log.exception("control request failed")
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}

    def _note_dropped(self, exc: BaseException) -> None:
        """A client that sent no line in time or went away: a debug line each, a summary at most once a period
        (a monitoring script that connects and never writes must not fill the journal)."""
        why = f"idle for {self.idle_timeout_s:g} s" if isinstance(exc, TimeoutError) else f"gone ({exc})"
        log.debug("control client dropped: %s", why)
        self.dropped += 1
        self._dropped_since_summary += 1
        now = time.monotonic()
        if now - self._last_summary >= DROP_SUMMARY_PERIOD_S:
            log.info("control socket: %d client(s) dropped without a request (idle or gone) since the last such "
                     "note; next note in %g s at the earliest", self._dropped_since_summary, DROP_SUMMARY_PERIOD_S)
            self._dropped_since_summary = 0
            self._last_summary = now


def _socket_alive(path: Path) -> bool:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        try:
            s.connect(str(path))
            return True
        except OSError:
            return False


def request(path: str | Path, cmd: str, timeout_s: float = 10.0, **fields: Any) -> dict[str, Any]:
    """Send one request to a running daemon and return its reply.

    :raises ControlError: no daemon at ``path``, permission denied, timeout, or a malformed reply.
    """
    path = Path(path)
    payload = json.dumps({"cmd": cmd, **fields}).encode("utf-8") + b"\n"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(timeout_s)
        try:
            s.connect(str(path))
        except FileNotFoundError:
            raise ControlError(f"{path}: no control socket (is `supervisor run` running?)") from None
        except PermissionError:
            raise ControlError(f"{path}: permission denied (join the rl-supervisor group)") from None
        except ConnectionRefusedError:
            raise ControlError(f"{path}: nobody listening (stale socket; is the daemon running?)") from None
        try:
            s.sendall(payload)
            chunks = []
            while True:
                chunk = s.recv(65536)
                if not chunk:
                    break
                chunks.append(chunk)
                if chunk.endswith(b"\n"):
                    break
        except TimeoutError:
            raise ControlError(f"{path}: no answer within {timeout_s:.0f} s") from None
    try:
        reply = json.loads(b"".join(chunks).decode("utf-8"))
    except (ValueError, UnicodeDecodeError):
        raise ControlError(f"{path}: malformed reply") from None
    if not isinstance(reply, dict):
        raise ControlError(f"{path}: malformed reply")
    return reply
