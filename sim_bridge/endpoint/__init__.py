"""The MAVLink endpoint of the simulator: looks like ArduPilot Copter 4.6 to any MAVLink client.

Rooms, bottom up: ``peers`` / ``transport`` (bytes, sockets, URLs), ``codec`` (MAVLink framing per link),
``vehicle`` (ArduCopter's state over ``BatchSim``; its rooms ``modes/`` with the mode table, ``arming``,
``boot``, ``failsafe``, ``navigation``, ``speeds``, constants in ``copter``), ``params`` (the table),
``mission_server`` / ``geo_items`` / ``mission_transfer`` (the item protocols), ``telemetry`` (message
builders), and the protocol side: ``server`` (sockets and dispatch), ``timeloop``, ``commands``,
``param_protocol``, ``messages``, ``lockstep_reboot``, ``routing``, ``links``.
"""
