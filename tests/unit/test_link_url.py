"""mission.link_url, the one parser of MAVProxy-style connection URLs, and what each caller (the daemon's link,
sim-bridge's listen URLs, the mission CLI's --connect) still refuses in its own words."""

from __future__ import annotations

import pytest

import mission.link as mission_link
import sim_bridge.endpoint.transport as sim_transport
import supervisor.link as daemon_link
import supervisor.link.transport as daemon_transport
from mission.link_url import LinkUrl, LinkUrlError, parse_link_url


@pytest.mark.parametrize(("url", "parsed"), [
    ("udpin:127.0.0.1:14550", LinkUrl("udpin", "127.0.0.1", 14550)),
    ("udpout:127.0.0.1:14551", LinkUrl("udpout", "127.0.0.1", 14551)),
    ("udp:0.0.0.0:14552", LinkUrl("udp", "0.0.0.0", 14552)),
    ("udpbcast:127.0.0.255:14550", LinkUrl("udpbcast", "127.0.0.255", 14550)),
    ("tcp:localhost:5760", LinkUrl("tcp", "localhost", 5760)),
    ("tcpin:127.0.0.1:65535", LinkUrl("tcpin", "127.0.0.1", 65535)),
    ("/dev/ttyAMA0:921600", LinkUrl("serial", device="/dev/ttyAMA0", baud=921600)),
    ("/dev/ttyUSB0,57600", LinkUrl("serial", device="/dev/ttyUSB0", baud=57600)),
    ("/dev/ttyACM0", LinkUrl("serial", device="/dev/ttyACM0", baud=115200)),
    ("/dev/serial/by-id/usb-CubeOrange:if00", LinkUrl("serial", device="/dev/serial/by-id/usb-CubeOrange:if00",
                                                       baud=115200)),  # a ':' that is not a baud rate
    ("COM3:57600", LinkUrl("serial", device="COM3", baud=57600)),
    ("com12", LinkUrl("serial", device="com12", baud=115200)),
])  # fmt: skip
def test_the_parser_takes_every_spelling(url: str, parsed: LinkUrl) -> None:
    assert parse_link_url(url) == parsed


@pytest.mark.parametrize(("url", "why"), [
    ("bogus", "expected SCHEME:HOST:PORT with SCHEME one of udpin, udpout, udp, udpbcast, tcp, tcpin or a serial"),
    ("bogus://x", "unknown scheme 'bogus', expected one of udpin, udpout"),
    ("serial:x:1", "unknown scheme 'serial'"),
    ("udpin:127.0.0.1", "expected SCHEME:HOST:PORT"),
    ("udpin:::1:14550", "expected SCHEME:HOST:PORT"),
    ("tcp::5760", "empty host"),
    ("tcp:127.0.0.1:http", "port 'http' is not a number"),
    ("tcp:127.0.0.1:", "port '' is not a number"),
    ("tcp:127.0.0.1:-1", "port '-1' is not a number"),
    ("tcp:127.0.0.1:0", "port 0 outside 1..65535"),
    ("udpout:127.0.0.1:99999", "port 99999 outside 1..65535"),
    ("/dev/ttyS0:0", "baud rate 0"),
])  # fmt: skip
def test_the_parser_says_what_is_wrong(url: str, why: str) -> None:
    with pytest.raises(LinkUrlError, match="^link URL ") as err:
        parse_link_url(url)
    assert why in err.value.why and repr(url) in str(err.value)


def test_a_caller_names_what_it_takes() -> None:
    with pytest.raises(LinkUrlError) as err:
        parse_link_url("/dev/ttyS0", schemes=("tcp",), serial=False)
    assert err.value.why == "serial devices are not taken here; expected SCHEME:HOST:PORT with SCHEME one of tcp"
    with pytest.raises(LinkUrlError, match="unknown scheme 'udpin', expected one of tcp$"):
        parse_link_url("udpin:127.0.0.1:5", schemes=("tcp",), serial=False)


DAEMON_EXPECTS = "expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or /dev/DEVICE:BAUD"


@pytest.mark.parametrize("url", ["tcpin:127.0.0.1:5760", "udpbcast:127.0.0.1:14550", "COM3:57600", "foo:1",
                                 "udpin:::1:14550"])
def test_the_daemon_refuses_what_it_cannot_open(url: str) -> None:
    with pytest.raises(daemon_link.LinkError) as err:
        daemon_link.parse_url(url)
    assert str(err.value) == f"bad link URL {url!r}: {DAEMON_EXPECTS}"


def test_the_daemon_reads_udp_as_udpin() -> None:
    assert daemon_link.parse_url("udp:127.0.0.1:14550") == LinkUrl("udpin", "127.0.0.1", 14550)


@pytest.mark.parametrize(("url", "why"), [
    ("udp:127.0.0.1:14550", "unknown scheme 'udp', expected one of tcp, udpin, udpout"),
    ("tcpin:127.0.0.1:5760", "unknown scheme 'tcpin', expected one of tcp, udpin, udpout"),
    ("/dev/ttyS0:57600", "serial devices are not taken here; expected SCHEME:HOST:PORT with SCHEME one of tcp, "
                         "udpin, udpout"),
    ("COM3", "serial devices are not taken here"),
    ("tcp:127.0.0.1", "expected SCHEME:HOST:PORT with SCHEME one of tcp, udpin, udpout"),
])  # fmt: skip
def test_sim_bridge_listens_on_network_urls_only(url: str, why: str) -> None:
    with pytest.raises(ValueError) as err:
        sim_transport.parse_url(url)
    assert str(err.value).startswith(f"listen URL {url!r}: {why}")


@pytest.mark.parametrize(("url", "why"), [
    ("bogus://x", "unknown scheme 'bogus'"),
    ("ttyAMA0", "expected SCHEME:HOST:PORT"),
    ("tcp:127.0.0.1", "expected SCHEME:HOST:PORT"),  # pymavlink itself exits the process on this one
    ("udpin:127.0.0.1:0", "outside 1..65535"),
])  # fmt: skip
def test_the_mission_cli_refuses_before_opening_anything(url: str, why: str) -> None:
    with pytest.raises(mission_link.LinkError) as err:
        mission_link.open_link(url, heartbeat_timeout_s=0.1)
    assert str(err.value).startswith(f"connection URL {url!r} not understood: ") and why in str(err.value)


def test_no_caller_keeps_a_parser_of_its_own() -> None:
    for module in (daemon_transport, sim_transport, mission_link):
        source = open(module.__file__, encoding="utf-8").read()
        assert "parse_link_url(" in source, module.__name__
        for own in ("rpartition(", ".split(\":\")", "_SCHEMES", "def serial_device"):
            assert own not in source, f"{module.__name__} parses URLs itself ({own})"
