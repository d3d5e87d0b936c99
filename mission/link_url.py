"""MAVLink connection URLs as MAVProxy spells them, parsed once for the daemon, sim-bridge and the mission CLI.

Network: ``SCHEME:HOST:PORT`` with SCHEME one of ``NETWORK_SCHEMES`` (``udp`` is MAVProxy's ``udpin``; what
``tcp`` means, client or server, is the caller's). Serial: an absolute device path or a Windows ``COMn``,
optionally ``:BAUD`` or ``,BAUD`` (115200 without). Which kinds a caller supports is the caller's to refuse.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

NETWORK_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
DEFAULT_BAUD = 115200
_WINDOWS_SERIAL = re.compile(r"COM\d+([:,]|$)", re.IGNORECASE)


class LinkUrlError(ValueError):
    """A URL that is not a MAVLink connection URL; ``why`` says what is wrong (without the URL)."""

    def __init__(self, url: str, why: str) -> None:
        super().__init__(f"link URL {url!r}: {why}")
        self.url = url
        self.why = why


@dataclass(frozen=True)
class LinkUrl:
    """A parsed URL: kind is a network scheme (as spelled) or 'serial'.

    :param kind: one of ``NETWORK_SCHEMES`` or "serial"
    :param host: IPv4 address or host name (network)
    :param port: 1..65535 (network)
    :param device: e.g. /dev/ttyAMA0 (serial)
    :param baud: bits per second (serial)
    """

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_link_url(url: str, schemes: tuple[str, ...] = NETWORK_SCHEMES, serial: bool = True) -> LinkUrl:
    """Parse a connection URL (see the module docstring).

    :param schemes: the network schemes the caller takes (any other is refused as unknown)
    :param serial: the caller takes serial devices
    :raises LinkUrlError: naming the URL and what is wrong with it, and what the caller takes
    """
    taken = ", ".join(schemes) + (" or a serial device" if serial else "")
    expected = f"SCHEME:HOST:PORT with SCHEME one of {taken}"
    if url.startswith("/") or _WINDOWS_SERIAL.match(url):
        if not serial:
            raise LinkUrlError(url, f"serial devices are not taken here; expected {expected}")
        for delim in (":", ","):
            device, sep, baud_s = url.rpartition(delim)
            if sep and device and _is_number(baud_s):
                if int(baud_s) == 0:
                    raise LinkUrlError(url, "baud rate 0")
                return LinkUrl("serial", device=device, baud=int(baud_s))
        return LinkUrl("serial", device=url, baud=DEFAULT_BAUD)
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise LinkUrlError(url, f"expected {expected}")
    if scheme not in schemes:
        raise LinkUrlError(url, f"unknown scheme {scheme!r}, expected one of {taken}")
    host, sep, port_s = rest.rpartition(":")
    if not sep or ":" in host:
        raise LinkUrlError(url, f"expected {expected}")
    if not host:
        raise LinkUrlError(url, "empty host")
    if not _is_number(port_s):
        raise LinkUrlError(url, f"port {port_s!r} is not a number")
    port = int(port_s)
    if not 0 < port < 65536:
        raise LinkUrlError(url, f"port {port} outside 1..65535")
    return LinkUrl(scheme, host=host, port=port)


def _is_number(text: str) -> bool:
    return text.isascii() and text.isdigit()
