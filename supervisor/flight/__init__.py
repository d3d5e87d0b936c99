"""The daemon's flight core: flies the autopilot's mission leg by leg in GUIDED, one room per role.

``machine`` (the Executor: states, operator requests, link inputs), ``run`` (one flight and its leg loop),
``preflight``, ``takeoff``, ``setpoint``, ``target_watch``, ``endings``, ``modes``, ``reports``, ``stops``.
"""

from supervisor.flight.machine import Executor
from supervisor.flight.preflight import contract_mismatch, load_policy
from supervisor.flight.stops import FlightStop, State

__all__ = ["Executor", "FlightStop", "State", "contract_mismatch", "load_policy"]
