"""The daemon flies a contract v2 policy against sim-bridge: its observations carry the leg plan (the next leg's
preview, zeros on the last leg) and its previous action, as the simulator's do (tests/unit/test_contract_v2.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from supervisor.flightlog import read_log
from supervisor.policy import Contract, NumpyPolicy, PolicyMetadata
from tests.daemonproc import CALM_TIMEOUT_S, DaemonProc, start_flight
from tests.simproc import SimBridge

REPO = Path(__file__).resolve().parents[2]
SQUARE = REPO / "mission" / "examples" / "square.yaml"


def test_the_daemon_flies_a_v2_policy_with_the_leg_plan_in_its_observation(tmp_path):
    contract = Contract.with_box(20.0, scaling_factor=0.015, version=2)  # the configuration's defaults, v2
    rng = np.random.default_rng(0)
    policy = NumpyPolicy([rng.normal(0, 0.3, (8, 26)), rng.normal(0, 0.3, (3, 8))], [np.zeros(8), np.zeros(3)],
                         "tanh", PolicyMetadata(contract=contract, command="test", seed=0))
    path = tmp_path / "v2.npz"
    policy.save(path)
    cfg = {"link": {"url": ""}, "flight": {"takeoff": True, "telemetry_timeout_s": CALM_TIMEOUT_S},
           "policy": {"path": str(path)}}
    with SimBridge(listen=["udpin", "tcp"], speedup=10.0, wind="3@45", seed=1) as sim:
        cfg["link"]["url"] = sim.client_url(0)
        with DaemonProc(cfg, workdir=tmp_path) as d:
            start_flight(sim, SQUARE, d)
            st = d.wait_status(lambda s: s["state"] == "idle" and s["flights"] >= 1, 60, "the flight to end")
            assert st["last_outcome"] == "completed", st
            records = read_log(d.flight_logs()[-1])
    start = next(r for r in records if r["kind"] == "start")
    assert start["contract"]["version"] == 2
    sp = [r for r in records if r["kind"] == "setpoint"]
    obs = np.array([r["observation"] for r in sp], float)
    action = np.array([r["action"] for r in sp], float)
    legs = np.array([r["leg"] for r in sp])
    assert obs.shape[1] == 26 and np.isfinite(obs).all()
    last = legs == legs.max()
    preview = np.abs(obs[:, 19:23]).sum(axis=1)
    assert (preview[last] == 0).all() and (preview[~last] > 0).all()  # the plan's last leg previews nothing
    # the previous action seen is the policy's last one (scaled by 1: the same numbers)
    np.testing.assert_allclose(obs[1:, 23:], action[:-1], atol=1e-6)
    np.testing.assert_array_equal(obs[0, 23:], 0.0)  # none at the flight's start
    # the leg direction of each setpoint is its leg's (unit, horizontal on the square's sides)
    np.testing.assert_allclose(np.linalg.norm(obs[:, 16:19], axis=1)[legs > 0], 1.0, atol=1e-6)
