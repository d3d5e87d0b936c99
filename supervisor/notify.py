"""systemd's sd_notify protocol, without libsystemd: one datagram per message to $NOTIFY_SOCKET.

``Notifier.ready()``, ``.status(text)``, ``.watchdog()``, ``.stopping()``; all are no-ops (returning False)
when the daemon does not run under systemd (no $NOTIFY_SOCKET). ``watchdog_interval_s`` is half of
$WATCHDOG_USEC, the rate systemd recommends for WATCHDOG=1 pings.
"""

from __future__ import annotations

import logging
import os
import socket

log = logging.getLogger("supervisor.notify")


class Notifier:
    """:param socket_path: override of $NOTIFY_SOCKET ('@name' = abstract namespace)."""

    def __init__(self, socket_path: str | None = None, watchdog_usec: str | None = None) -> None:
        self.path = socket_path if socket_path is not None else os.environ.get("NOTIFY_SOCKET")
        usec = watchdog_usec if watchdog_usec is not None else os.environ.get("WATCHDOG_USEC")
        try:
            self.watchdog_interval_s: float | None = int(usec) / 2e6 if usec else None
        except ValueError:
            log.warning("ignoring WATCHDOG_USEC=%r (not an integer)", usec)
            self.watchdog_interval_s = None
        self._sock: socket.socket | None = None

    @property
    def enabled(self) -> bool:
        return bool(self.path)

    def notify(self, message: str) -> bool:
        """Send one notification ('READY=1', 'STATUS=...', ...). Errors are logged, never raised: the
        daemon must not die because systemd's socket went away."""
        if not self.path:
            return False
        address = "\0" + self.path[1:] if self.path.startswith("@") else self.path
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                self._sock.setblocking(False)
            self._sock.sendto(message.encode("utf-8"), address)
            return True
        except OSError as exc:
            log.warning("sd_notify %r to %s failed: %s", message.split("=")[0], self.path, exc)
            return False

    def ready(self, status: str = "") -> bool:
        return self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
