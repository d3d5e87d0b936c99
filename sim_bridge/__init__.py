"""The simulated aircraft: Tarot T-18 physics, wind, an ArduPilot-style autopilot and its MAVLink endpoint."""

# the flying daemon needs none of this, so a companion-computer install leaves numba out; `sim-bridge` and
# `python -m sim_bridge` say so in one line (sim_bridge.cli.main) instead of a traceback
NEEDS_NUMBA = "the simulator needs numba, which this install leaves out: pip install 'rl-supervisor[sim]'"
