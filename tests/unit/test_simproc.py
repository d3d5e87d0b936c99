"""The shared sim-bridge process fixture's pure helpers (the process itself is exercised in tests/interop)."""

import socket

import pytest

from tests.simproc import SimBridge, client_url_for, free_port, wait_for


def test_free_port_is_bindable_on_loopback() -> None:
    for kind, sock_type in (("tcp", socket.SOCK_STREAM), ("udp", socket.SOCK_DGRAM)):
        port = free_port(kind)
        with socket.socket(socket.AF_INET, sock_type) as sock:
            sock.bind(("127.0.0.1", port))


@pytest.mark.parametrize(
    ("listen", "client"),
    [
        ("tcp:127.0.0.1:5760", "tcp:127.0.0.1:5760"),
        ("udpin:127.0.0.1:14550", "udpout:127.0.0.1:14550"),
        ("udpout:127.0.0.1:14551", "udpin:127.0.0.1:14551"),
    ],
)
def test_client_url_mirrors_the_listen_url(listen: str, client: str) -> None:
    assert client_url_for(listen) == client


def test_listen_kinds_get_loopback_ports_and_the_command_line_carries_them() -> None:
    sim = SimBridge("--home", "1,2,3", listen=["tcp", "udpin"], lockstep=True, seed=7, wind="5@90")
    assert [url.split(":")[:2] for url in sim.endpoints] == [["tcp", "127.0.0.1"], ["udpin", "127.0.0.1"]]
    cmd = sim.command()
    assert cmd[1:3] == ["-m", "sim_bridge.cli"]
    assert cmd.count("--listen") == 2 and "--lockstep" in cmd and cmd[-2:] == ["--home", "1,2,3"]
    assert cmd[cmd.index("--seed") + 1] == "7" and cmd[cmd.index("--wind") + 1] == "5@90"
    with pytest.raises(ValueError, match="speedup or lockstep"):
        SimBridge(speedup=10, lockstep=True)


def test_wait_for_returns_the_value_or_names_what_timed_out() -> None:
    calls = iter([0, 0, 42])
    assert wait_for(lambda: next(calls), 1.0, "the third call") == 42
    with pytest.raises(TimeoutError, match="never-true thing"):
        wait_for(lambda: False, 0.05, "never-true thing")
