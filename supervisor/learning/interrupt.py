"""SIGTERM handled as Ctrl-C by the research commands, so that a run stopped by `kill`, systemd or a batch
scheduler keeps what it learnt (NAME_interrupted.zip, tune's best so far) as Ctrl-C does.

The handler raises KeyboardInterrupt where the signal lands, as Python's own SIGINT handler does. An exception
raised there can be swallowed (seen: inside numba's ctypes callback while it loads compiled code, "Exception
ignored on calling ctypes callback function"), so the request is also kept in a flag that the training loops
check at safe points (``check``): the run stops at its next step either way.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_requested = threading.Event()


def requested() -> bool:
    """A SIGTERM has arrived during the current command."""
    return _requested.is_set()


def check() -> None:
    """Raise KeyboardInterrupt when a SIGTERM has arrived (the loops' safe points)."""
    if _requested.is_set():
        raise KeyboardInterrupt


@contextmanager
def sigterm_as_interrupt(raise_at_once: bool = True) -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt (once: a repeated SIGTERM while the partial result is
    saved does not abort that save) and sets the flag ``check`` reads; the flag is cleared on leaving, so that
    later calls in the same process (a library user's) are not stopped. Outside the main thread the signal is
    left alone. ``raise_at_once=False`` only sets the flag: the run stops at its next safe point, never inside
    a database write (a tune worker interrupted inside one left its trial RUNNING in the shared study)."""
    _requested.clear()
    if threading.current_thread() is not threading.main_thread():
        try:
            yield
        finally:
            _requested.clear()
        return

    def on_sigterm(signum: int, frame: object) -> None:
        if _requested.is_set():
            return
        _requested.set()
        if raise_at_once:
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        _requested.clear()
