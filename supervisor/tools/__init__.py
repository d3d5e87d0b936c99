"""Tools beside the flying code: the demo and the daemon's and the learning stack's benchmarks (`python -m
supervisor.tools.demo`, `... .bench`, `... .learning_bench`). Nothing on the daemon's path imports them."""
