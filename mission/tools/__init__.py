"""Tools beside the mission package: its benchmark (`python -m mission.tools.bench`) and the lossy loopback relay
it and the tests put between a client and a vehicle. No mission command imports them."""
