"""MAVProxy, run non-interactively against sim-bridge: connect, fetch parameters, change mode, exit.

MAVProxy (the MAVProxy 1.8 package in the venv) is driven through its stdin like a scripted operator;
its stdout is checked with deadlines. It is started with `--master` only (no `--out`, so no UDP outputs
to anywhere), `--no-state` (no logs written) and without the terrain module (which downloads SRTM tiles
from the internet); a test checks every socket it holds is on 127.0.0.1. A pymavlink connection on a
second sim-bridge endpoint cross-checks what MAVProxy says.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from tests.simproc import SimBridge, command_long, recv_match_deadline, wait_for

pytestmark = pytest.mark.slow  # ~15 s: MAVProxy tries MAVFTP for the parameters before it falls back

MODULES = ("log,signing,wp,rally,fence,ftp,param,relay,tuneopt,arm,mode,calibration,rc,auxopt,misc,cmdlong,"
           "battery,output,adsb,layout")  # MAVProxy's defaults minus terrain (internet tile downloads)


def mavproxy_path() -> str:
    here = Path(sys.executable).parent / "mavproxy.py"
    found = str(here) if here.exists() else shutil.which("mavproxy.py")
    if not found:
        pytest.fail("mavproxy.py not found beside the venv's python nor on PATH (MAVProxy is a dev dependency)")
    return found


class MAVProxy:
    """A MAVProxy process with stdin for commands and its stdout collected by a reader thread."""

    def __init__(self, master_url: str, workdir: str) -> None:
        self.workdir = Path(workdir)
        env = dict(os.environ, PYTHONUNBUFFERED="1", HOME=workdir)
        env.pop("DISPLAY", None)
        self.cmd = [sys.executable, mavproxy_path(), f"--master={master_url}", "--no-state",
                    f"--state-basedir={workdir}", f"--default-modules={MODULES}", "--source-system=255"]
        self.proc = subprocess.Popen(self.cmd, cwd=workdir, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.output = ""
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for chunk in iter(lambda: self.proc.stdout.readline(), ""):
            with self._lock:
                self.output += chunk

    def send(self, line: str) -> int:
        """Type a command; returns the output position before it (for :meth:`expect`)."""
        with self._lock:
            pos = len(self.output)
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return pos

    def expect(self, pattern: str, timeout_s: float, since: int = 0) -> re.Match[str]:
        """Wait for ``pattern`` (regex) in the output after ``since``."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                text = self.output[since:]
            match = re.search(pattern, text)
            if match:
                return match
            if time.monotonic() >= deadline or self.proc.poll() is not None:
                raise AssertionError(
                    f"MAVProxy did not print /{pattern}/ within {timeout_s:.0f} s (exit code {self.proc.poll()});"
                    f" its output since then:\n{text[-3000:]}")
            time.sleep(0.05)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


def socket_addresses(pid: int) -> list[tuple[str, str, str]]:
    """(protocol, local, remote) of every IPv4/IPv6 TCP/UDP socket the process holds (from /proc)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for proto in ("tcp", "udp", "tcp6", "udp6"):
        table = Path(f"/proc/{pid}/net/{proto}")
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                found.append((proto, decode_address(fields[1]), decode_address(fields[2])))
    return found


def decode_address(hex_addr: str) -> str:
    host, port = hex_addr.split(":")
    if len(host) == 8:
        ip = ".".join(str(int(host[i:i + 2], 16)) for i in (6, 4, 2, 0))
    else:  # IPv6: report as hex; loopback is ::1, unspecified is all zeros
        ip = "::1" if host.endswith("01000000") and set(host[:24]) == {"0"} else ("::" if set(host) == {"0"} else host)
    return f"{ip}:{int(port, 16)}"


def is_loopback_or_unset(addr: str) -> bool:
    ip = addr.rsplit(":", 1)[0]
    return ip.startswith("127.") or ip in ("::1", "0.0.0.0", "::")


@pytest.fixture(scope="module")
def setup():
    with SimBridge(listen=["tcp", "udpin"], speedup=2, seed=21) as sim, \
            tempfile.TemporaryDirectory(prefix="mavproxy-") as workdir:
        probe = sim.connect(1, source_system=254)
        # MAVProxy starts once home exists, so it cannot have heard the HOME_POSITION sent when home was set
        wait_for(lambda: command_long(probe, 512, [242]).result == 0 and probe.recv_match(
            type="HOME_POSITION", blocking=True, timeout=0.5) is not None, 20.0, "home to exist")
        mp = MAVProxy(sim.client_url(0), workdir)
        try:
            yield sim, probe, mp
        finally:
            mp.stop()


def test_mavproxy_connects(setup):
    _, _, mp = setup
    mp.expect(r"Detected vehicle 1:1|online system 1", 30.0)


def test_mavproxy_param_fetch_gets_every_parameter(setup):
    _, probe, mp = setup
    probe.mav.param_request_read_send(1, 1, b"GUID_TIMEOUT", -1)
    reply = recv_match_deadline(probe, "PARAM_VALUE", 10.0, condition=lambda m: m.param_id == "GUID_TIMEOUT")
    count = reply.param_count
    pos = mp.send("param fetch")
    match = mp.expect(r"Received (\d+) parameters", 90.0, since=pos)  # after MAVFTP is tried and given up
    assert int(match.group(1)) == count, f"MAVProxy received {match.group(1)} parameters, the vehicle has {count}"
    pos = mp.send("param show GUID_TIMEOUT")
    mp.expect(r"GUID_TIMEOUT\s+3(\.0+)?\b", 10.0, since=pos)


def test_mavproxy_param_set_reaches_the_vehicle(setup):
    _, probe, mp = setup
    mp.send("param set WPNAV_SPEED 275")
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        probe.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
        pv = recv_match_deadline(probe, "PARAM_VALUE", 5.0, condition=lambda m: m.param_id == "WPNAV_SPEED")
        if abs(pv.param_value - 275) < 1e-3:
            return
        time.sleep(0.2)
    pytest.fail(f"WPNAV_SPEED is {pv.param_value} after MAVProxy's 'param set WPNAV_SPEED 275'\n{mp.output[-2000:]}")


def test_mavproxy_mission_load_and_save(setup):
    sim, probe, mp = setup
    probe.mav.command_long_send(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE HOME_POSITION
    home = recv_match_deadline(probe, "HOME_POSITION", 10.0)
    lat0, lon0, alt0 = home.latitude / 1e7, home.longitude / 1e7, home.altitude / 1000
    rows = [(0, 1, 0, 16, lat0, lon0, alt0)]
    rows += [(i, 0, 3, 16, lat0 + dn * 1e-4, lon0 + de * 1e-4, 10.0 + i)
             for i, (dn, de) in enumerate([(1, 0), (1, 1), (0, 1)], start=1)]
    workdir = mp.workdir
    plan = workdir / "square.waypoints"
    plan.write_text("QGC WPL 110\n" + "".join(
        f"{seq}\t{cur}\t{frame}\t{cmd}\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{alt:.2f}\t1\n"
        for seq, cur, frame, cmd, lat, lon, alt in rows))
    pos = mp.send(f"wp load {plan}")
    mp.expect(r"Sent all 4 waypoints", 30.0, since=pos)
    probe.mav.mission_request_list_send(1, 1, 0)
    count = recv_match_deadline(probe, "MISSION_COUNT", 10.0)
    assert count.count == 4, f"the vehicle holds {count.count} items after MAVProxy's upload of 4"
    probe.mav.mission_ack_send(1, 1, 0, 0)
    saved = workdir / "saved.waypoints"
    pos = mp.send(f"wp save {saved}")
    mp.expect(r"Saved 4 waypoints to", 30.0, since=pos)
    lines = saved.read_text().splitlines()
    assert lines[0].startswith("QGC WPL 110"), lines[:2]
    back = [ln.split("\t") for ln in lines[1:]]
    for (seq, _, frame, cmd, lat, lon, alt), got in zip(rows[1:], back[1:], strict=True):
        assert int(got[0]) == seq and int(got[2]) == frame and int(got[3]) == cmd, got
        assert float(got[8]) == pytest.approx(lat, abs=1e-6) and float(got[9]) == pytest.approx(lon, abs=1e-6)
        assert float(got[10]) == pytest.approx(alt, abs=0.01)
    assert int(back[0][2]) == 0 and float(back[0][10]) == pytest.approx(alt0, abs=0.5), "home must be AMSL"


def test_mavproxy_learns_home_with_get_home_position(setup):
    """MAVProxy's wp module asks MAV_CMD_GET_HOME_POSITION every 2 s until a HOME_POSITION arrives (HOME_POSITION
    is in no stream group); ArduPilot answers it with HOME_POSITION. Commands relative to home need it."""
    sim, _, mp = setup
    deadline = time.monotonic() + 15.0
    while True:  # "status HOME_POSITION" prints the last one MAVProxy received, if any
        pos = mp.send("status HOME_POSITION")
        try:
            mp.expect(r"HOME_POSITION \{latitude", 1.0, since=pos)
            break
        except AssertionError:
            if time.monotonic() > deadline:
                raise AssertionError(f"MAVProxy has no HOME_POSITION after 15 s\n{sim.log_tail()}") from None
    pos = mp.send("wp moverelhome 1 5 90")  # waypoint 1 of the mission loaded above: 5 m east of home
    found = mp.expect(r"Moved WP 1 5.0m bearing 90.0 from home|Need home", 30.0, since=pos)
    assert found.group(0) != "Need home", f"MAVProxy has no home position\n{mp.output[pos:][-1500:]}"
    assert "command 410" not in sim.log_text(), "MAV_CMD_GET_HOME_POSITION was not served"


def test_mavproxy_mode_change(setup):
    _, probe, mp = setup
    pos = mp.send("mode GUIDED")
    mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 15.0, since=pos)
    recv_match_deadline(probe, "HEARTBEAT", 10.0, condition=lambda m: m.get_srcComponent() == 1 and m.custom_mode == 4)
    mp.expect(r"GUIDED>|Mode GUIDED", 10.0, since=pos)
    pos = mp.send("mode LOITER")
    mp.expect(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 15.0, since=pos)
    recv_match_deadline(probe, "HEARTBEAT", 10.0, condition=lambda m: m.get_srcComponent() == 1 and m.custom_mode == 5)


def test_mavproxy_uses_only_loopback_sockets(setup):
    _, _, mp = setup
    sockets = socket_addresses(mp.proc.pid)
    assert sockets, "MAVProxy holds no sockets at all (it should hold its --master TCP connection)"
    outside = [s for s in sockets if not (is_loopback_or_unset(s[1]) and is_loopback_or_unset(s[2]))]
    assert not outside, f"MAVProxy sockets beyond loopback: {outside}"
    wildcard = [s for s in sockets if s[1].startswith(("0.0.0.0", "::"))]
    assert not wildcard, f"MAVProxy listens on all interfaces: {wildcard}"


def test_mavproxy_exits_on_command(setup):
    sim, _, mp = setup
    mp.send("set requireexit True")
    mp.send("exit")
    assert mp.proc.stdin is not None
    mp.proc.stdin.close()  # MAVProxy's stdin reader blocks in input() until EOF, even after 'exit'
    try:
        code = mp.proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        pytest.fail(f"MAVProxy still running 20 s after 'exit'\n{mp.output[-2000:]}")
    # MAVProxy 1.8 ends its main loop with sys.exit(1) whatever the reason; a traceback would be a failure.
    # Only up to its teardown: its main thread unloads the modules without first joining its main_loop thread,
    # which may still be handling a message in a module being unloaded ("Exception in thread main_loop", cut
    # short by the sys.exit; once in a clean-clone run), MAVProxy's own race
    assert "Unloading module" in mp.output, "MAVProxy did not shut its modules down"
    session = mp.output[:mp.output.index("Unloading module")]
    assert "Traceback" not in session, session[-3000:]
    assert code in (0, 1), f"MAVProxy exit code {code}"
    assert sim.alive(), "sim-bridge died when MAVProxy disconnected"
