"""The local control socket: a Unix domain stream socket (mode 0660), one JSON request per line.

Requests ``{"cmd": "status" | "fly" | "abort" | "land", ...}``; answers ``{"ok": true, ...}`` or
``{"ok": false, "error": "..."}``. The client side (``request``) is what `supervisor status|fly|abort|land`
use; it is plain blocking sockets (the CLI is not the daemon).
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import socket
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

log = logging.getLogger("supervisor.control")

Handler = Callable[[dict[str, Any]], Awaitable[dict[str, Any]]]
MAX_REQUEST_BYTES = 4096


class ControlError(RuntimeError):
    """The control socket could not be reached or answered with an error."""


class ControlServer:
    """:param path: the socket file (its directory is created; a stale socket file is replaced).
    :param handler: ``async handler(request) -> reply``; exceptions become ``{"ok": false}`` replies."""

    def __init__(self, path: str | Path, handler: Handler) -> None:
        self.path = Path(path)
        self.handler = handler
        self._server: asyncio.AbstractServer | None = None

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

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            async with asyncio.timeout(5.0):
                line = await reader.readline()
            try:
                request = json.loads(line.decode("utf-8") or "null")
                if not isinstance(request, dict) or not isinstance(request.get("cmd"), str):
                    raise ValueError('expected a JSON object with a "cmd" string')
                reply = await self.handler(request)
            except (ValueError, UnicodeDecodeError) as exc:
                reply = {"ok": False, "error": f"bad request: {exc}"}
            except Exception as exc:
                log.exception("control request failed")
                reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            writer.write((json.dumps(reply) + "\n").encode("utf-8"))
            await writer.drain()
        except (TimeoutError, ConnectionError, asyncio.LimitOverrunError, ValueError) as exc:
            log.warning("control client dropped: %s", exc)
        finally:
            writer.close()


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
