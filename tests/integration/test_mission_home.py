"""`VehicleLink.home` against a real lock-step `sim-bridge`: before the EKF origin is set the vehicle has neither
home nor origin, and the answer (None) comes after one wait, not one wait per message; once set, home comes back.
"""

from __future__ import annotations

import time

import pytest

from mission.link import VehicleLink
from tests.simproc import SimBridge


def test_home_is_none_after_one_wait_then_found_once_the_origin_is_set() -> None:
    with SimBridge(lockstep=True, seed=2) as sim:
        conn = sim.connect()
        link = VehicleLink(conn, conn.target_system, 1)
        started = time.monotonic()
        assert link.home(timeout_s=1.5) is None  # simulated time is frozen at boot: no origin yet
        waited_s = time.monotonic() - started
        # asked for together: one window of 1.5 s (the earlier code waited 1.5 s for each message, 3 s)
        assert 1.5 <= waited_s < 2.7, waited_s

        sim.advance(conn, 2.0)  # the boot sets the EKF origin, and home with it, at 1.5 s
        home = link.home(timeout_s=10.0)
        assert home is not None
        assert (home.lat_deg, home.lon_deg) == pytest.approx((-35.363262, 149.165237), abs=1e-6)
