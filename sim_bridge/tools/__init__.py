"""Tools beside the simulator: its benchmarks and the gain tuning that wrote default.parm (`python -m
sim_bridge.tools.bench`, `... .endpoint_bench`, `... .tuning`). sim-bridge itself imports none of them."""
