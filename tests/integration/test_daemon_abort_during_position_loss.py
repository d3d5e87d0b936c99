"""An operator's abort while the daemon waits out a position loss (HEARTBEATs continuing) asks for
BRAKE itself, so the ground station must not also hear 'RL supervisor off (...): GUIDED holds' from it."""

from __future__ import annotations

from supervisor.flight.machine import ORPHAN_TEXT
from tests.daemonproc import DaemonProc, square_mission_items
from tests.simproc import wait_for
from tests.unit.supervisor_peer import BRAKE, AutopilotPeer

LOCAL_POSITION_NED, ATTITUDE = 32, 30


def test_abort_during_a_position_loss_is_not_announced_as_guided_holding(tmp_path):
    with AutopilotPeer(mission_items=square_mission_items(side_m=30.0)) as peer:
        cfg = {"link": {"url": peer.url_for_daemon},
               "flight": {"telemetry_timeout_s": 1.0, "preflight_timeout_s": 4.0}}
        with DaemonProc(cfg, args=["--no-policy"], workdir=tmp_path) as d:
            d.wait_status(lambda s: s["position_age_s"] is not None and s["position_age_s"] < 0.5, 10, "telemetry")
            assert d.control("fly")["ok"]
            d.wait_status(lambda s: s["state"] == "flying", 10, "flying")
            for msg_id in (LOCAL_POSITION_NED, ATTITUDE):  # the position estimate goes, HEARTBEATs go on
                peer.rates_hz.pop(msg_id, None)
            d.wait_status(lambda s: s["state"] == "link_lost", 4, "link_lost")
            beats = len(peer.heartbeats_sent)
            wait_for(lambda: len(peer.heartbeats_sent) > beats, 3, "a HEARTBEAT after the loss")
            reply = d.control("abort")
            assert reply["ok"] and "BRAKE accepted" in reply["message"], reply
            d.wait_status(lambda s: s["state"] == "idle", 5, "idle")
            assert peer.mode == BRAKE
        # (the peer starts armed in GUIDED: the daemon's start-up report of a vehicle it does not command is not
        # the flight's)
        assert [r.msg.text for r in peer.of_type("STATUSTEXT") if r.msg.text != ORPHAN_TEXT] == []
