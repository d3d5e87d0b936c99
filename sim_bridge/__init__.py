"""The simulated aircraft: Tarot T-18 physics, wind, an ArduPilot-style autopilot and its MAVLink endpoint."""

import importlib.util as _importlib_util

if _importlib_util.find_spec("numba") is None:  # the flying daemon needs none of this; say what to install
    raise ImportError("sim_bridge needs numba, which a companion-computer install leaves out: "
                      "pip install 'rl-supervisor[sim]'")
