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


def pytest_collection_modifyitems(items) -> None:
    def rank(item) -> int:
        parts = item.path.parts
        return next((i for i, name in enumerate(_DIRECTORY_ORDER) if name in parts), len(_DIRECTORY_ORDER))

    items.sort(key=rank)  # stable: the order inside each directory stays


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
