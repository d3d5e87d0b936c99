"""Ctrl-C and SIGTERM, one stop for the research commands: a run stopped by a terminal, `kill`, systemd or a
batch scheduler keeps what it learnt (NAME_interrupted.zip, tune's best so far) either way.

The handler raises KeyboardInterrupt where the signal lands, as Python's own SIGINT handler does. An exception
raised there can be swallowed (seen: inside numba's ctypes callback while it loads compiled code, "Exception
ignored on calling ctypes callback function"), so the stop is also kept in a flag, with the signal that asked
for it, which the training loops check at safe points (``check``): the run stops at its next step either way.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_signal: list[int] = []  # the signal that asked for the stop, once one has (one at most): the flag
_depth = 0  # active contexts: a nested one (tune's wait loop inside its command's) keeps the outer's stop


def requested() -> bool:
    """A stop (Ctrl-C or SIGTERM) has arrived during the current command."""
    return bool(_signal)


def received_signal() -> int | None:
    """The signal that asked for the stop (signal.SIGINT or signal.SIGTERM), None before one."""
    return _signal[0] if _signal else None


def check() -> None:
    """Raise KeyboardInterrupt when a stop has arrived (the loops' safe points)."""
    if _signal:
        raise KeyboardInterrupt


@contextmanager
def stops_as_interrupt(signals: Sequence[int] = STOP_SIGNALS, raise_at_once: bool = True) -> Iterator[None]:
    """Within the block each of ``signals`` raises KeyboardInterrupt (once: a second Ctrl-C or SIGTERM while the
    partial result is saved does not abort that save) and sets the flag ``check`` reads; the flag is cleared on
    leaving, so that later calls in the same process (a library user's) are not stopped. Outside the main
    thread the signals are left alone; inside an active context a nested one changes nothing.
    ``raise_at_once=False`` only sets the flag: the run stops at its next safe point, never inside a database
    write (a tune worker interrupted inside one left its trial RUNNING in the shared study)."""
    global _depth
    if _depth > 0 or threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_stop(signum: int, frame: object) -> None:
        if _signal:
            return
        _signal.append(signum)
        if raise_at_once:
            raise KeyboardInterrupt

    _signal.clear()
    previous = {s: signal.signal(s, on_stop) for s in signals}
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        for s, handler in previous.items():
            signal.signal(s, handler)
        _signal.clear()
