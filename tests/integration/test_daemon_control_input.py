"""The real `supervisor run` behind its control socket, fed bad input by a real Unix-socket client (issue 17,
defect 9): a string where a bool belongs starts no flight, 3 KB of '[' is a one-line error and no traceback.

No vehicle is needed: the daemon serves its control socket while its link waits on a silent loopback port.
"""

from __future__ import annotations

import json
import socket

from tests.daemonproc import DaemonProc
from tests.simproc import free_port


def _raw(path: str, payload: bytes) -> dict:
    with socket.socket(socket.AF_UNIX) as s:
        s.settimeout(5.0)
        s.connect(path)
        s.sendall(payload)
        data = b""
        while not data.endswith(b"\n"):
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    assert data.count(b"\n") == 1, data
    return json.loads(data)


def test_the_daemon_refuses_loose_types_and_deep_json_in_one_line(tmp_path):
    cfg = {"link": {"url": f"udpout:127.0.0.1:{free_port('udp')}"}}
    with DaemonProc(cfg, workdir=tmp_path) as d:
        reply = _raw(d.socket, b'{"cmd": "fly", "no_policy": "yes please"}\n')
        assert reply == {"ok": False, "error": 'bad request: fly: no_policy must be true or false, got "yes please"'}
        reply = _raw(d.socket, b"[" * 3000 + b"\n")
        assert reply == {"ok": False, "error": "bad request: JSON nested deeper than 4 levels"}
        st = d.status()
        assert st["state"] == "idle" and st["flights"] == 0, st  # no flight was started
        assert not d.has_line("Traceback") and not d.has_line("RecursionError"), d.log_tail()
