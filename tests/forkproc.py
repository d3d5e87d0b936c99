"""The project's programs (sim-bridge, `supervisor`, `mission`) run as child processes forked from this warm
test process instead of started by exec.

Why: each exec'd start spends its first 0.3 s (the CLIs, the daemon: numpy, pymavlink) to 1 s (sim-bridge: numba
and its compiled kernels) of CPU importing, and the suite starts ~600 of them on a 2-core machine. A forked
child runs the very ``main`` its console script runs, in its own process, with its own sockets, signals and
exit code; only the interpreter start and the imports are shared, loaded once per test process.

What a child does not share: every descriptor it inherits (the test's sockets and pipes) is pointed at
/dev/null, so a connection the test closes is closed and a stale object finalised in the child closes nothing
the child opened; signals are reset to their defaults; stdin is /dev/null, stdout/stderr what the caller gives.

``TESTS_EXEC=1`` (or the callers' own switches) starts every program by exec instead, as the README's commands do;
tests that check what a process imports start it by exec always.
"""

from __future__ import annotations

import gc
import importlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent
_warmed: set[str] = set()


def exec_wanted() -> bool:
    """Every program by exec (TESTS_EXEC=1), as the README's commands start them."""
    return os.environ.get("TESTS_EXEC") == "1"


class ForkedMain:
    """A Popen look-alike (pid, poll, wait, send_signal, kill, terminate, returncode) for ``entry``'s main
    function ("package.module:function") run with ``argv`` in a forked child.

    :param stdout_fd: descriptor the child's stdout goes to
    :param stderr_fd: descriptor its stderr goes to (default: the same as stdout)
    :param warm: run once per test process before the first fork of ``entry`` (e.g. load compiled kernels)
    """

    def __init__(self, entry: str, argv: Sequence[str], *, stdout_fd: int, stderr_fd: int | None = None,
                 warm: Callable[[], None] | None = None, program: str = "") -> None:
        self.args = [program or entry, *argv]
        self.returncode: int | None = None
        self.stdout: Any = None  # as Popen's: the caller may attach the read end of the child's output pipe
        module_name, function_name = entry.split(":")
        if entry not in _warmed:
            importlib.import_module(module_name)
            if warm is not None:
                warm()
            _warmed.add(entry)
        parent = os.getpid()
        gc.freeze()  # the child's collector then leaves the parent's objects (and their shared pages) alone
        try:
            self.pid = os.fork()
        finally:
            if os.getpid() == parent:
                gc.unfreeze()
        if self.pid == 0:
            _child(module_name, function_name, list(argv), stdout_fd,
                   stdout_fd if stderr_fd is None else stderr_fd, self.args[0])  # never returns

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            time.sleep(0.005)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _child(module_name: str, function_name: str, argv: list[str], stdout_fd: int, stderr_fd: int,
           program: str) -> None:
    code = 1
    try:
        devnull = os.open(os.devnull, os.O_RDWR)
        os.dup2(devnull, 0)
        os.dup2(stdout_fd, 1)
        os.dup2(stderr_fd, 2)
        for name in os.listdir("/proc/self/fd"):
            fd = int(name)
            if fd > 2 and fd != devnull:
                try:
                    os.dup2(devnull, fd)
                except OSError:  # the listing's own descriptor, gone already
                    pass
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGALRM, signal.SIGUSR1, signal.SIGUSR2):
            signal.signal(sig, signal.SIG_DFL)
        import faulthandler
        import io
        import logging

        faulthandler.disable()
        sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the process's stdin for its whole life
        sys.stdout = io.TextIOWrapper(open(1, "wb", buffering=0, closefd=False), write_through=True)  # noqa: SIM115
        sys.stderr = io.TextIOWrapper(open(2, "wb", buffering=0, closefd=False), write_through=True)  # noqa: SIM115
        sys.__stdout__, sys.__stderr__, sys.__stdin__ = sys.stdout, sys.stderr, sys.stdin
        logging.root.handlers.clear()  # the test process's (pytest's capture) handlers
        logging.root.setLevel(logging.WARNING)
        os.chdir(REPO_ROOT)
        sys.argv = [program, *argv]
        main = getattr(importlib.import_module(module_name), function_name)
        result = main(argv)
        code = result if isinstance(result, int) else 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if not isinstance(exc.code, int) and exc.code is not None:
            print(exc.code, file=sys.stderr)
    except BaseException:  # noqa: BLE001 - into the log, as an exec'd process prints it
        import traceback

        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def run_main(entry: str, argv: Sequence[str], *, timeout_s: float, program: str,
             exec_command: Sequence[str]) -> subprocess.CompletedProcess[str]:
    """``entry``'s main with ``argv`` to completion, its stdout and stderr captured apart (``subprocess.run``'s
    answer); by exec of ``exec_command + argv`` when exec_wanted()."""
    if exec_wanted():
        return subprocess.run([*exec_command, *argv], cwd=REPO_ROOT, capture_output=True, text=True,
                              timeout=timeout_s)
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = ForkedMain(entry, argv, stdout_fd=out.fileno(), stderr_fd=err.fileno(), program=program)
        try:
            code = proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            raise
        out.seek(0)
        err.seek(0)
        return subprocess.CompletedProcess([program, *argv], code, out.read().decode(errors="replace"),
                                           err.read().decode(errors="replace"))
