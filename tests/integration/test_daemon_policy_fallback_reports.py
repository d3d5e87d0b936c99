"""A policy that fails at every setpoint, end to end: a real `sim-bridge`, the real `supervisor run` with the
shipped policy, and a loopback UDP relay that turns the autopilot's ATTITUDE roll into NaN (a failed AHRS
field, a corrupted route), so every observation is non-finite and every setpoint falls back to the plain leg.

The fallback is right; the daemon used to log it as a warning at every setpoint (3 a second into journald),
and `supervisor status` showed nothing but that line, the flight's other reports pushed out.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from supervisor.flightlog import read_log
from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, UdpRelay, start_flight

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"
POLICY = REPO / "supervisor" / "policies" / "wind_5n_90.npz"


class NanAttitudeRelay(UdpRelay):
    """Forwards the simulator's ATTITUDE to the daemon with roll = NaN, re-encoded as from the autopilot."""

    def _rewrite(self, data, msgs, from_daemon):  # noqa: ANN001 - as UdpRelay._rewrite
        if from_daemon:
            return data
        if not hasattr(self, "_encoder"):  # one encoder: its sequence numbers run on as the autopilot's do
            self._encoder = self._mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        encoder = self._encoder
        out = b""
        for m in msgs:
            if m.get_type() == "ATTITUDE" and m.get_srcComponent() == 1:
                m.roll = math.nan
                out += bytes(m.pack(encoder))
            else:
                out += bytes(m.get_msgbuf())
        return out


@pytest.mark.skipif(not POLICY.exists(), reason=f"{POLICY.name} not shipped")
def test_a_policy_failing_at_every_setpoint_is_logged_once_and_counted(tmp_path):
    from tests.simproc import SimBridge

    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, seed=28) as sim:
        with NanAttitudeRelay(int(sim.client_url(0).rsplit(":", 1)[1])) as relay:
            cfg = {"link": {"url": relay.url_for_daemon}, "policy": {"path": str(POLICY)},
                   "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S}}
            with DaemonProc(cfg, workdir=tmp_path) as d:
                start_flight(sim, SQUARE, d)
                began = time.monotonic()
                st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] == 1, 60, "the flight to end")
                took_s = time.monotonic() - began
                assert st["last_outcome"] == "completed", st
                records = read_log(d.flight_logs()[-1])
    setpoints = [r for r in records if r["kind"] == "setpoint"]
    assert len(setpoints) > 30 and all(r["setpoint_ned_m"] == r["target_ned_m"] for r in setpoints)  # fallbacks
    failed = [line for line in d.lines if "policy failed" in line and "since it was last logged" not in line]
    assert 1 <= len(failed) <= 1 + took_s / 10, failed  # the first, then at most one per 10 s
    summary = [line for line in d.lines if "more like this since it was last logged: policy failed" in line]
    assert len(summary) == 1, d.log_tail()
    count = int(summary[0].split("WARNING supervisor.executor: ")[1].split()[0])
    reported = sum(int(line.split("(")[-1].split()[0]) for line in failed if "more like this in the last" in line)
    assert len(failed) + count + reported == len(setpoints), (len(failed), count, reported, len(setpoints))
