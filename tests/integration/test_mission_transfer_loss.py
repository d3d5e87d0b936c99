"""Mission transfers through a seeded lossy loopback UDP relay at 20, 30 and 40 % loss each way (issue 17, "Also").

The client asks on while the vehicle still answers some of its tries (mission.transfer.AnswerRate) instead of
giving up after a fixed ``retries`` in a row, so a bad radio costs time, not the transfer; a vehicle that stops
answering is still given up on with a message saying so, and the overall deadline bounds every transfer. Times
are scaled down (item timeout 0.1 s, the vehicle re-asking every 0.1 s instead of ArduPilot's 1 s) so the runs
take seconds; the answer-rate logic does not depend on the scale.
"""

from __future__ import annotations

import time

import pytest

from mission.mavlink_items import mission_to_wire
from mission.model import ItemKind, Mission, MissionItem
from mission.transfer import AnswerRate, MissionClient, MissionTransferError
from tests.integration.test_mission_transfer import (
    HOME,
    LossyRelay,
    ScriptedVehicle,
    _client_connection,
    _same_items,
    free_udp_port,
)


def _mission(n: int = 12) -> Mission:
    items = [MissionItem(ItemKind.TAKEOFF, alt_m=10.0)]
    items += [MissionItem.from_local_ned(ItemKind.WAYPOINT, (10.0 * (k % 4), 10.0 * (k // 4), -10.0))
              for k in range(n - 2)]
    return Mission(items=items + [MissionItem(ItemKind.LAND)])


def _transfer(drop: float, seed: int, deadline_s: float = 60.0,
              phases: list[float] | None = None) -> tuple[float, str | None, ScriptedVehicle]:
    """Upload then download through the relay; (seconds taken, error or None, the vehicle). ``phases`` gets the
    seconds each transfer took."""
    phases = [] if phases is None else phases
    peer = ScriptedVehicle(free_udp_port(), resend_s=0.1)
    peer.start()
    relay = LossyRelay(peer.conn.port.getsockname()[1], drop=drop, seed=seed)
    relay.start()
    conn = _client_connection(relay.port)
    start = time.monotonic()
    try:
        client = MissionClient(conn, item_timeout_s=0.1, retries=2, deadline_s=deadline_s)
        mission = _mission()
        try:
            client.upload(mission, home=HOME)
            phases.append(time.monotonic() - start)
            sent = mission_to_wire(mission, home=HOME)
            _same_items(sent, peer.stored)  # what the vehicle stored, not what the client believes
            got = client.download_items()
            phases.append(time.monotonic() - start - phases[0])
            _same_items(sent, got)
        except MissionTransferError as exc:
            phases.append(time.monotonic() - start - sum(phases))
            return time.monotonic() - start, str(exc), peer
        return time.monotonic() - start, None, peer
    finally:
        conn.close()
        relay.close()
        peer.close()


@pytest.mark.parametrize(("drop", "seed"), [(0.2, 3), (0.3, 5)], ids=["20%", "30%"])
def test_transfers_succeed_through_a_lossy_link(drop: float, seed: int) -> None:
    """Without the adaptive count, 3 tries in a row unanswered (retries=2) end the transfer: at 30 % loss each
    way about 1 exchange in 8 has that run, so a 12-item upload and download almost never completed."""
    elapsed, error, _ = _transfer(drop, seed)
    assert error is None, error
    assert elapsed < 60.0


def test_at_40_percent_a_transfer_succeeds_or_fails_clearly_within_its_deadline() -> None:
    phases: list[float] = []
    _, error, _ = _transfer(0.4, 7, deadline_s=20.0, phases=phases)
    # each transfer within its deadline; an upload's verifying download (after a lost final ACK) has its own
    assert phases and phases[0] < 2 * 20.0 + 2.0 and all(t < 20.0 + 2.0 for t in phases[1:]), phases
    if error is not None:
        assert "\n" not in error
        assert "deadline" in error or "silent for" in error, error


def test_a_vehicle_that_stops_answering_is_still_given_up_on_quickly() -> None:
    """A clean link, then silence: the answers seen say the link is good, so the silence means the vehicle is gone."""
    peer = ScriptedVehicle(free_udp_port(), resend_s=0.1, mute_after=4)
    peer.start()
    conn = _client_connection(peer.conn.port.getsockname()[1])
    try:
        client = MissionClient(conn, item_timeout_s=0.1, retries=2, deadline_s=30.0)
        start = time.monotonic()
        with pytest.raises(MissionTransferError, match=r"no answer from the vehicle after item \d+: silent for \d+ "
                                                       r"tries of 0.1 s \(it had answered \d+ of \d+ tries before\)"):
            client.upload(_mission(), home=HOME)
        assert time.monotonic() - start < 3.0  # far from the 30 s deadline
    finally:
        conn.close()
        peer.close()


def test_answer_rate_tolerates_longer_silences_on_lossier_links() -> None:
    def allowed(answered_of_tries: list[bool], exchanges: int = 8) -> int:
        rate = AnswerRate(min_misses=3, exchanges=exchanges)
        for answered in answered_of_tries:
            rate.sent()
            if answered:
                rate.heard()
        return rate.allowed_misses()

    assert allowed([]) == 3  # nothing heard yet: the plain retry count (a silent vehicle fails as fast as before)
    assert allowed([True] * 20) == 3  # a clean link: the same
    clean, lossy, very_lossy = allowed([True, True, False] * 10), allowed([True, False] * 10), allowed(
        [True, False, False] * 10)
    assert 3 <= clean < lossy < very_lossy
    # the current silence does not count: ten more unanswered tries do not raise the allowance
    rate = AnswerRate(min_misses=3, exchanges=8)
    for answered in [True, False] * 10:
        rate.sent()
        if answered:
            rate.heard()
    before = rate.allowed_misses()
    for _ in range(10):
        rate.sent()
    assert rate.allowed_misses() == before
