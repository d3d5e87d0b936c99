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
    assert f"rate refused: {refusal}" in capsys.readouterr().out.splitlines()  # a `name: value` line


# --- strict requests, bounded input, quiet idle clients (issue 17, defect 9) ------------------------------------

def _raw(path, payload: bytes, timeout_s: float = 5.0) -> bytes:
    """Send raw bytes over a real Unix socket and read the one reply line."""
    import socket

    with socket.socket(socket.AF_UNIX) as s:
        s.settimeout(timeout_s)
        s.connect(str(path))
        s.sendall(payload)
        s.shutdown(socket.SHUT_WR)
        chunks = []
        while not b"".join(chunks).endswith(b"\n"):
            chunk = s.recv(65536)
            if not chunk:
                break
            chunks.append(chunk)
    return b"".join(chunks)


def _strict_server(path, seen: list):
    from supervisor.control import REQUESTS

    async def record(req):
        seen.append(req)
        return {"ok": True}

    loop = asyncio.new_event_loop()
    server = ControlServer(path, record, requests=REQUESTS, idle_timeout_s=0.2)
    loop.run_until_complete(server.start())
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()

    def stop():
        asyncio.run_coroutine_threadsafe(server.close(), loop).result(5)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5)
        loop.close()

    return server, stop


@pytest.mark.parametrize(("payload", "error"), [
    ({"cmd": "fly", "no_policy": "yes please"}, 'bad request: fly: no_policy must be true or false, got "yes please"'),
    ({"cmd": "fly", "no_policy": 1}, "bad request: fly: no_policy must be true or false, got 1"),
    ({"cmd": "fly", "no_policy": None}, "bad request: fly: no_policy must be true or false, got null"),
    ({"cmd": "fly", "nopolicy": True}, "bad request: fly: unknown field 'nopolicy' (it takes no_policy)"),
    ({"cmd": "status", "verbose": True}, "bad request: status: unknown field 'verbose' (it takes no fields)"),
    ({"cmd": "abort", "reason": ["x"]}, 'bad request: abort: reason must be a string, got ["x"]'),
    ({"cmd": "takeoff"}, "bad request: unknown command 'takeoff' (expected status, fly, abort, land)"),
])
def test_requests_are_typed_strictly_and_never_reach_the_handler(tmp_path, payload, error):
    import json

    seen: list = []
    path = tmp_path / "c.sock"
    _, stop = _strict_server(path, seen)
    try:
        reply = json.loads(_raw(path, json.dumps(payload).encode() + b"\n"))
        assert reply == {"ok": False, "error": error}
        assert seen == []  # "yes please" starts no flight
        assert request(path, "fly", no_policy=True) == {"ok": True}
        assert request(path, "abort", reason="operator") == {"ok": True}
        assert seen == [{"cmd": "fly", "no_policy": True}, {"cmd": "abort", "reason": "operator"}]
    finally:
        stop()


@pytest.mark.parametrize(("payload", "error"), [
    (b"[" * 3000 + b"\n", "bad request: JSON nested deeper than 4 levels"),
    (b'{"cmd": "status", "x": ' + b"{" * 3000 + b"\n", "bad request: JSON nested deeper than 4 levels"),
    (b'{"cmd": "status", "x": "' + b"a" * 5000 + b'"}\n', "bad request: request longer than 4096 bytes"),
    (b"[" * 5000 + b"\n", "bad request: request longer than 4096 bytes"),
    (b'{"cmd": "abort", "reason": "[[[[[[[[[[[["}\n', None),  # brackets inside a string are no nesting
])
def test_size_and_nesting_are_bounded_before_parsing(tmp_path, caplog, payload, error):
    import json
    import logging

    seen: list = []
    path = tmp_path / "c.sock"
    _, stop = _strict_server(path, seen)
    try:
        with caplog.at_level(logging.DEBUG, logger="supervisor.control"):
            reply = json.loads(_raw(path, payload))
    finally:
        stop()
    if error is None:
        assert reply == {"ok": True} and seen == [{"cmd": "abort", "reason": "[[[[[[[[[[[["}]
    else:
        assert reply == {"ok": False, "error": error} and seen == []
    assert not [r for r in caplog.records if r.exc_info or r.levelno >= logging.WARNING]  # no traceback


def test_idle_clients_are_dropped_quietly_with_one_summary(tmp_path, caplog):
    import logging
    import socket

    from tests.simproc import wait_for

    path = tmp_path / "c.sock"
    server, stop = _strict_server(path, [])
    idle = []
    try:
        with caplog.at_level(logging.DEBUG, logger="supervisor.control"):
            for _ in range(20):
                s = socket.socket(socket.AF_UNIX)
                s.connect(str(path))
                idle.append(s)
            wait_for(lambda: server.dropped >= 20, 10.0, "20 idle clients dropped")
            assert request(path, "status")["ok"]  # the server still answers
    finally:
        for s in idle:
            s.close()
        stop()
    records = [r for r in caplog.records if r.name == "supervisor.control" and "dropped" in r.getMessage()]
    assert not [r for r in records if r.levelno >= logging.WARNING]
    assert len([r for r in records if r.levelno == logging.DEBUG]) == 20
    summaries = [r for r in records if r.levelno == logging.INFO]
    assert len(summaries) == 1 and "1 client(s) dropped" in summaries[0].getMessage()


def test_check_request_without_a_schema_passes_any_command():
    from supervisor.control import RequestError, check_request, json_depth_exceeds

    assert check_request({"cmd": "boom", "x": 1}, None) == {"cmd": "boom", "x": 1}
    with pytest.raises(RequestError, match='"cmd" string'):
        check_request([1], None)
    assert json_depth_exceeds(b"[[[[[", 4) and not json_depth_exceeds(b'[[[["[[[[\\"[["]]]]', 4)


def test_a_timeout_inside_the_handler_is_answered_not_taken_for_an_idle_client(tmp_path):
    async def slow(req):
        raise TimeoutError("no COMMAND_ACK")

    path = tmp_path / "c.sock"
    stop = _serve(path, slow)
    try:
        assert request(path, "abort") == {"ok": False, "error": "TimeoutError: no COMMAND_ACK"}
    finally:
        stop()
