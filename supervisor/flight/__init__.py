"""The daemon's flight core: flies the autopilot's mission leg by leg in GUIDED, one room per role.

``machine`` (the Executor: states, operator requests, link inputs), ``run`` (one flight and its leg loop),
``preflight``, ``target_watch``, ``setpoint``, ``endings``, ``reports``, ``stops``; see docs/architecture.md.
"""

from supervisor.flight.machine import Executor
from supervisor.flight.preflight import contract_mismatch, load_policy
from supervisor.flight.stops import FlightStop, State

__all__ = ["Executor", "FlightStop", "State", "contract_mismatch", "load_policy"]
