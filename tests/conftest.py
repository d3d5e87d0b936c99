"""Suite-wide set-up: compile the simulator's numba kernels once, in this process, before any test starts.

numba caches compiled kernels next to the sources (``cache=True``). On a fresh checkout the first user
compiles them, which takes tens of seconds; doing it here means every `sim-bridge` subprocess a test starts
loads them from the cache instead of racing its ready-line deadline with a cold compile.
"""

from __future__ import annotations

import time

from hypothesis import settings

# property tests draw the same examples on every run and machine (the suite is seeded throughout): a failure
# found once is found again, and a pass is not luck of the draw
settings.register_profile("deterministic", derandomize=True, database=None)
settings.load_profile("deterministic")


# `make test` runs files on xdist workers (--dist loadfile --no-loadscope-reorder) in this order: the directories whose
# files fly real processes for a minute or more first, the many short unit files last, so that they fill the end of
# the run instead of one worker finishing a long flight file alone
_DIRECTORY_ORDER = ("integration", "faults", "interop", "unit")
# the files that take a minute or more on a loaded 2-core machine (2026-12-24), longest first: handed out before
# everything else (longest-first scheduling); a file missing here only costs time, never a result
_LONGEST_FILES = ("test_pymavlink_behaviour.py", "test_daemon_sim.py", "test_daemon_foreign_target.py",
                  "test_daemon_peer.py", "test_evolve.py", "test_nan_telemetry.py", "test_training.py",
                  "test_research_commands.py")


def pytest_collection_modifyitems(items) -> None:
    def rank(item) -> tuple[int, int]:
        if item.path.name in _LONGEST_FILES:
            return (0, _LONGEST_FILES.index(item.path.name))
        parts = item.path.parts
        return (1, next((i for i, name in enumerate(_DIRECTORY_ORDER) if name in parts), len(_DIRECTORY_ORDER)))

    items.sort(key=rank)  # stable: the order inside each file and directory stays


def pytest_sessionstart(session) -> None:  # noqa: ARG001 - pytest hook signature
    started = time.monotonic()
    from sim_bridge.core import BatchSim

    sim = BatchSim(2, seed=0)
    sim.arm()
    sim.step(2)
    try:  # the endpoint may compile kernels of its own
        import sim_bridge.endpoint  # noqa: F401
    except ImportError:
        pass
    elapsed = time.monotonic() - started
    if elapsed > 2.0:
        print(f"\nconftest: simulator kernels compiled in {elapsed:.1f} s (cached for the rest of the run)")
