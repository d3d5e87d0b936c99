"""The simulated aircraft: Tarot T-18 physics, wind, an ArduPilot-style autopilot and its MAVLink endpoint."""
