"""Port spray against sim-bridge's udpin endpoint (issue 17 #3, #10).

sim-bridge used to give every new source address a peer slot (8 of them) and to push out the longest silent
peer for a newcomer: 64 eight-byte datagrams from new ports in 0.35 s evicted the daemon mid-flight
(link_lost, BRAKE). Now only an address that sent a valid MAVLink frame earns a slot, and a newcomer takes a
full endpoint's slot only from a peer silent for UDPIN_PEER_STALE_S. The log stays short under the spray
(#10: the repeat limiter groups lines by kind, not by the port or value they name).
"""

from __future__ import annotations

import contextlib
import random
import re
import selectors
import socket
import time
from pathlib import Path

from sim_bridge.endpoint import transport
from sim_bridge.endpoint.transport import MAX_UDPIN_PEERS, UDPIN_PEER_STALE_S, EndpointUrl, UdpInEndpoint
from supervisor.link import mavlink2
from tests.daemonproc import DaemonProc, start_flight
from tests.simproc import SimBridge, recv_match_deadline, wait_for

SQUARE = Path(__file__).resolve().parents[2] / "mission" / "examples" / "square.yaml"


def _valid_frame(sysid: int) -> bytes:
    """A CRC-valid MAVLink 2 HEARTBEAT from ``sysid`` (what a spray that knows MAVLink sends)."""
    return bytes(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink2.MAVLink(None, srcSystem=sysid)))


def _spray(port: int, count: int, rng: random.Random, valid_every: int = 2) -> None:
    """``count`` datagrams to 127.0.0.1:``port``, each from a new source port: 8 random bytes, and every
    ``valid_every``-th a valid frame instead."""
    # every socket stays open until the last datagram is sent: a closed one's port may be handed out again, and a
    # datagram from a port already given a slot is a known peer's, not a newcomer's (a CI run counted 88 of 89)
    with contextlib.ExitStack() as sockets:
        for i in range(count):
            s = sockets.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
            s.bind(("127.0.0.1", 0))
            data = _valid_frame(100 + i % 100) if valid_every and i % valid_every == 0 else rng.randbytes(8)
            s.sendto(data, ("127.0.0.1", port))


def _udpin_port(sim: SimBridge) -> int:
    return int(sim.endpoints[0].rsplit(":", 1)[1])


def test_a_port_spray_mid_flight_does_not_evict_the_daemon(tmp_path):
    rng = random.Random(17)
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=6) as sim:
        cfg = {"link": {"url": sim.client_url(0)}, "flight": {"takeoff": True, "telemetry_timeout_s": 1.0}}
        with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d)
            d.wait_status(lambda s: s["state"] == "flying" and s["leg"] >= 1, 40, "flying leg 1")
            t0 = time.monotonic()
            _spray(_udpin_port(sim), 96, rng)  # half junk, half valid frames, each from a new port
            spray_s = time.monotonic() - t0
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, 90, "the flight to end")
            assert st["last_outcome"] == "completed", (st, f"spray took {spray_s:.2f} s")
        sim.stop()  # the limiter's summaries are written on the way out
        log = sim.log_text()
    assert "forgetting the longest silent" not in log and "its slot given" not in log
    # the daemon had (at least) one of the 8 slots: at most 7 valid newcomers took the free ones, the other 41
    # and the 48 junk datagrams were turned away (the log says so a few times, then a summary with the count)
    refusals = [int(n) for n in re.findall(r"(\d+) such datagrams so far", log)]
    assert max(refusals) >= 96 - (MAX_UDPIN_PEERS - 1), log


def test_ten_thousand_junk_datagrams_from_new_ports_leave_a_short_log_and_a_working_vehicle():
    rng = random.Random(10)
    with SimBridge(listen=["udpin", "tcp"], speedup=5.0, seed=7) as sim:
        gcs = sim.connect(1)
        port = _udpin_port(sim)
        socks = []
        try:
            for _ in range(200):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", 0))
                socks.append(s)
            sent = 0
            for _ in range(50):
                for s in socks:  # 200 ports x 50: 10,000 datagrams, none of them MAVLink
                    s.sendto(b"\xfd" + rng.randbytes(rng.randint(1, 40)), ("127.0.0.1", port))
                    sent += 1
                time.sleep(0.001)  # ~10 ms per round: a flood sim-bridge can read, not a kernel-buffer test
        finally:
            for s in socks:
                s.close()
        assert sent == 10_000
        gcs.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
        recv_match_deadline(gcs, "PARAM_VALUE", 10.0)  # still answering
        assert sim.alive()
        sim.stop()  # the limiter's summaries are written on the way out
        lines = sim.log_text().splitlines()
    refused = [ln for ln in lines if "no valid MAVLink frame in its datagram" in ln]
    assert len(lines) < 40, f"{len(lines)} log lines:\n" + "\n".join(lines[:60])
    assert [ln for ln in refused if "more like this" in ln], "no summary of the datagrams left out"
    assert not [ln for ln in lines if "client connected: udpin" in ln], "junk earned a peer slot"


# --- the slot rules on the endpoint itself (real loopback sockets, no simulator) ---------------------------
class _Bridge:
    """The server's side of an endpoint: a datagram counts as MAVLink when it starts with 0xFD."""

    def __init__(self) -> None:
        self.connected: list[transport.Peer] = []
        self.disconnected: list[transport.Peer] = []

    def on_connect(self, peer: transport.Peer) -> None:
        self.connected.append(peer)

    def on_data(self, peer: transport.Peer, data: bytes) -> int:
        return 1 if data[:1] == b"\xfd" else 0

    def on_disconnect(self, peer: transport.Peer) -> None:
        self.disconnected.append(peer)


def _pump(ep: UdpInEndpoint, sel: selectors.BaseSelector, until, what: str) -> None:
    def step():
        for key, events in sel.select(timeout=0.05):
            ep.handle(key, events)
        return until()

    wait_for(step, 5.0, what, poll_s=0.0)


def test_only_mavlink_earns_a_slot_and_a_live_peer_is_never_pushed_out():
    sel = selectors.DefaultSelector()
    bridge = _Bridge()
    ep = UdpInEndpoint(EndpointUrl("udpin", "127.0.0.1", 0), sel, bridge.on_connect, bridge.on_data,
                       bridge.on_disconnect)
    addr = ep.sock.getsockname()
    clients = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(MAX_UDPIN_PEERS + 2)]
    try:
        for c in clients:
            c.bind(("127.0.0.1", 0))
        junk = clients[0]
        junk.sendto(b"\x00" * 8, addr)
        _pump(ep, sel, lambda: ep.refused_sources == 1, "the junk refused")
        assert ep.peers == {} and len(bridge.connected) == len(bridge.disconnected) == 1  # a trial, undone
        for c in clients[1:MAX_UDPIN_PEERS + 1]:
            c.sendto(b"\xfd", addr)
        _pump(ep, sel, lambda: len(ep.peers) == MAX_UDPIN_PEERS, "every slot taken")
        first = ep.peers[clients[1].getsockname()]
        newcomer = clients[MAX_UDPIN_PEERS + 1]
        newcomer.sendto(b"\xfd", addr)
        _pump(ep, sel, lambda: ep.refused_sources == 2, "the newcomer refused while every peer is live")
        assert newcomer.getsockname() not in ep.peers and not first.closed
        first.last_heard_wall_s -= UDPIN_PEER_STALE_S + 1.0  # the first peer falls silent
        newcomer.sendto(b"\xfd", addr)
        _pump(ep, sel, lambda: newcomer.getsockname() in ep.peers, "the newcomer in the stale peer's slot")
        assert first.closed and first in bridge.disconnected and len(ep.peers) == MAX_UDPIN_PEERS
    finally:
        for c in clients:
            c.close()
        ep.close()
        sel.close()
