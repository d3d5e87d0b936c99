"""The control socket: a real Unix stream socket, mode 0660, JSON lines, clear client errors."""

from __future__ import annotations

import asyncio
import os
import stat
import threading

import pytest

from supervisor.control import ControlError, ControlServer, request


def _serve(path, handler):
    loop = asyncio.new_event_loop()
    server = ControlServer(path, handler)
    loop.run_until_complete(server.start())
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()

    def stop():
        asyncio.run_coroutine_threadsafe(server.close(), loop).result(5)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5)
        loop.close()

    return stop


async def handler(req):
    if req["cmd"] == "boom":
        raise ValueError("kaput")
    return {"ok": True, "echo": req}


def test_request_reply_and_socket_mode(tmp_path):
    path = tmp_path / "run" / "control.sock"
    stop = _serve(path, handler)
    try:
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o660
        reply = request(path, "status", extra=1)
        assert reply == {"ok": True, "echo": {"cmd": "status", "extra": 1}}
        bad = request(path, "boom")
        assert bad["ok"] is False and "kaput" in bad["error"]
    finally:
        stop()
    assert not path.exists()


def test_malformed_requests_get_an_error_reply(tmp_path):
    import socket

    path = tmp_path / "c.sock"
    stop = _serve(path, handler)
    try:
        for payload in (b"not json\n", b"[1,2]\n", b'{"cmd": 3}\n', b"\xff\xfe\n"):
            with socket.socket(socket.AF_UNIX) as s:
                s.settimeout(5)
                s.connect(str(path))
                s.sendall(payload)
                assert b'"ok": false' in s.recv(4096)
    finally:
        stop()


def test_client_errors_are_specific(tmp_path):
    with pytest.raises(ControlError, match="no control socket"):
        request(tmp_path / "none.sock", "status")


def test_stale_socket_file_is_replaced_but_a_live_one_is_not(tmp_path):
    import socket

    path = tmp_path / "c.sock"
    stale = socket.socket(socket.AF_UNIX)
    stale.bind(str(path))
    stale.close()  # the file stays, nobody listens
    stop = _serve(path, handler)
    try:
        assert request(path, "status")["ok"]
        loop = asyncio.new_event_loop()
        with pytest.raises(ControlError, match="already listening"):
            loop.run_until_complete(ControlServer(path, handler).start())
        loop.close()
    finally:
        stop()


def test_refuses_to_replace_a_regular_file(tmp_path):
    path = tmp_path / "c.sock"
    path.write_text("precious")
    loop = asyncio.new_event_loop()
    with pytest.raises(ControlError, match="not a socket"):
        loop.run_until_complete(ControlServer(path, handler).start())
    loop.close()
    assert path.read_text() == "precious"


def test_cli_output_piped_into_head_is_not_an_error(tmp_path):
    import subprocess
    import sys

    async def big_status(req):
        return {"ok": True, "status": {"state": "idle", "events": [f"event {k}" * 20 for k in range(5000)]}}

    path = tmp_path / "control.sock"
    stop = _serve(path, big_status)
    try:
        proc = subprocess.run(f"{sys.executable} -m supervisor.cli status --json --socket {path} | head -c 10",
                              shell=True, capture_output=True, text=True, timeout=30)
    finally:
        stop()
    assert proc.stdout == "{\n  \"ok\": "[:10]
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_plain_status_names_a_refused_message_rate(tmp_path, capsys):
    """docs/daemon.md: `supervisor status` lists the refused streams, not only `--json`."""
    from supervisor.cli import main

    refusal = "LOCAL_POSITION_NED at 20 Hz: SET_MESSAGE_INTERVAL refused: MAV_RESULT_DENIED"

    async def status(req):
        return {"ok": True, "status": {"state": "idle", "leg": 0, "legs": 0, "mode": "GUIDED", "link_age_s": 0.1,
                                       "link": {"url": "udpout:127.0.0.1:14550", "rx_messages": 3, "rx_bad": 0,
                                                "rx_rejected_unsigned": 0, "reconnects": 0,
                                                "streams_refused": {"LOCAL_POSITION_NED": refusal}}}}

    path = tmp_path / "control.sock"
    stop = _serve(path, status)
    try:
        assert main(["status", "--socket", str(path)]) == 0
    finally:
        stop()
    assert f"rate refused {refusal}" in capsys.readouterr().out.splitlines()
