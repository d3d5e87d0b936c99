"""The fault-injection suite (issue 17): the probes an attacker on loopback or a failing link would make, each
bounded, seeded and on 127.0.0.1 only.

- garbage and absurd CRC-valid frames into both processes: test_garbage.py
- port spray against sim-bridge's udpin: test_port_spray.py
- forged signed frames, sender pinning: test_daemon_link.py (daemon), test_sim_signing.py (sim-bridge)
- NaN telemetry fields one by one, NaN positions for longer than the deadline: test_nan_telemetry.py
- kill -9 and restart mid-flight: test_daemon_restart.py
- the end action with no sticks, LOITER without RC: test_end_action.py
- wind beyond the tilt limit: test_beyond_authority.py
- malformed mission files: test_mission_fuzz.py
- 20/30/40 % packet loss on mission transfers: tests/integration/test_mission_transfer_loss.py
"""
