"""sd_notify over a real Unix datagram socket, as systemd provides it."""

from __future__ import annotations

import socket

from supervisor.notify import Notifier


def _listener(path):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    return sock


def test_ready_status_watchdog_arrive_as_datagrams(tmp_path):
    path = str(tmp_path / "notify.sock")
    with _listener(path) as sock:
        n = Notifier(socket_path=path, watchdog_usec="3000000")
        assert n.enabled and n.watchdog_interval_s == 1.5
        assert n.ready("waiting")
        assert sock.recv(4096) == b"READY=1\nSTATUS=waiting"
        assert n.status("flying leg 2/4")
        assert sock.recv(4096) == b"STATUS=flying leg 2/4"
        assert n.watchdog()
        assert sock.recv(4096) == b"WATCHDOG=1"
        assert n.stopping()
        assert sock.recv(4096) == b"STOPPING=1"
        n.close()


def test_abstract_namespace_socket():
    name = f"rlsup-test-{id(object())}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind("\0" + name)
        sock.settimeout(2.0)
        assert Notifier(socket_path="@" + name).ready()
        assert sock.recv(100) == b"READY=1"


def test_without_systemd_everything_is_a_quiet_no_op(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    n = Notifier()
    assert not n.enabled and n.watchdog_interval_s is None
    assert n.ready() is False and n.watchdog() is False


def test_vanished_socket_is_logged_not_raised(tmp_path, caplog):
    n = Notifier(socket_path=str(tmp_path / "gone.sock"))
    assert n.ready() is False
    assert "sd_notify" in caplog.text
