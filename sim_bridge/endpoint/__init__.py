"""The MAVLink endpoint of the simulator: looks like ArduPilot Copter 4.6 to any MAVLink client.

Layers, bottom up: ``transport`` (sockets), ``codec`` (MAVLink framing per link), ``vehicle`` (flight modes,
arming, GUIDED targets, failsafes over ``BatchSim``), ``params``, ``mission_server``, ``telemetry`` (message
builders), and ``server`` (the time loop and the dispatch of messages to the layers).
"""
