"""The `mission` CLI on files: exit codes, one-line errors, --json, --help everywhere (no vehicle needed)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mission.cli import main
from mission.formats import load_mission

REPO = Path(__file__).resolve().parents[2]
SQUARE = str(REPO / "mission" / "examples" / "square.yaml")
LANGLEY = str(REPO / "mission" / "examples" / "langley.yaml")
PLAN = str(Path(__file__).parent / "data" / "mission" / "qgc_simple.plan")


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("command", ["validate", "show", "convert", "upload", "download", "clear", "plot"])
def test_help_everywhere(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    assert f"usage: mission {command}" in capsys.readouterr().out


def test_validate_and_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "validate", LANGLEY)
    assert code == 0 and "10 items, 66 legs, 1240.0 m" in out
    code, out, _ = run(capsys, "--json", "validate", PLAN)
    assert code == 0 and json.loads(out)["ok"] is True


def test_show_table_and_estimate(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "show", SQUARE)
    assert code == 0
    assert "total 40.0 m in 4 legs; estimated 0 min 13 s at 3 m/s" in out
    code, out, _ = run(capsys, "show", LANGLEY, "--json", "--speed", "2", "--box", "10")
    data = json.loads(out)
    assert data["leg_count"] > 66 and max(leg["length_m"] for leg in data["legs"]) <= 10.0
    assert data["estimated_time_s"] == pytest.approx(data["total_length_m"] / 2.0, abs=0.1)
    assert data["items"][1] == {"index": 1, "seq": 2, "type": "waypoint", "north_m": 0.0, "east_m": 0.0,
                                "alt_m": 30.0, "alt_frame": "relative"}


def test_convert_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    wpl = tmp_path / "sq.waypoints"
    code, _, err = run(capsys, "convert", SQUARE, str(wpl))
    assert code == 1 and "give the local mission an origin" in err and not wpl.exists()
    code, _, err = run(capsys, "convert", SQUARE, str(wpl), "--origin=-35.3632621,149.1652374,584.09")
    assert code == 0, err
    back = tmp_path / "back.yaml"
    assert run(capsys, "convert", str(wpl), str(back), "--local")[0] == 0
    original, again = load_mission(SQUARE), load_mission(back)
    for a, b in zip(original.items, again.items, strict=True):
        if a.ned_m is not None:
            assert b.ned_m == pytest.approx(a.ned_m, abs=1e-6)
    code, _, err = run(capsys, "convert", SQUARE, str(tmp_path / "x.plan"))
    assert code == 1 and "writing QGroundControl .plan files is not supported" in err


def test_plot_writes_a_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "langley.png"
    code, out, _ = run(capsys, "plot", LANGLEY, "-o", str(png))
    assert code == 0 and "66 legs" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["langley.png"]  # no temporary left behind


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["validate", "/nonexistent.yaml"], "mission: error: /nonexistent.yaml: cannot read: No such file"),
        (["show", __file__], "unknown mission file type '.py'"),
        (["upload", SQUARE, "--connect", "bogus://x"], "connection URL 'bogus://x' not understood"),
    ],
)
def test_failures_are_one_line(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, *argv)
    assert code == 1 and out == ""
    assert err.count("\n") == 1 and message in err


def test_json_failure(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nitems:\n  - {type: waypoint, north_m: x, east_m: 0}\n")
    code, out, err = run(capsys, "--json", "validate", str(bad))
    assert code == 1
    assert json.loads(out) == {"ok": False, "error": f"{bad}:3:31: items[0].north_m: expected a number, got text 'x'"}


def test_no_vehicle_fails_within_the_heartbeat_deadline(capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    with socket.socket() as s:  # a closed loopback port: connection refused
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, _, err = run(capsys, "clear", "--connect", f"udpout:127.0.0.1:{port}", "--heartbeat-timeout", "0.5")
    assert code == 1 and "no HEARTBEAT from a vehicle on udpout:127.0.0.1:" in err


def test_real_process_prints_no_traceback(tmp_path: Path) -> None:
    junk = tmp_path / "junk.yaml"
    junk.write_bytes(bytes(range(256)))
    proc = subprocess.run([sys.executable, "-m", "mission.cli", "validate", str(junk)], capture_output=True,
                          text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 1
    assert proc.stderr == f"mission: error: {junk}: binary data (NUL bytes), not a mission text file\n"


def test_lat_lon_mission_without_origin_is_shown_and_valid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "g.yaml"
    path.write_text("version: 1\nitems:\n  - {type: waypoint, lat_deg: -35.3632, lon_deg: 149.1652, alt_m: 10}\n"
                    "  - {type: waypoint, lat_deg: -35.3630, lon_deg: 149.1652, alt_m: 10}\n")
    code, out, _ = run(capsys, "show", str(path))
    assert code == 0 and "legs shown about the first lat/lon item" in out
    assert "total 22.2 m in 2 legs" in out  # 2e-4 deg of latitude


def test_amsl_items_without_an_origin_are_not_planned_as_heights_above_home(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "mixed.yaml"
    path.write_text("version: 1\nitems:\n"
                    "  - {type: waypoint, lat_deg: -35.3632, lon_deg: 149.1652, alt_m: 30}\n"
                    "  - {type: waypoint, lat_deg: -35.3630, lon_deg: 149.1652, alt_m: 600, alt_frame: amsl}\n")
    for command in ("validate", "show"):
        code, out, err = run(capsys, command, str(path))
        assert code == 1 and out == ""
        assert "cannot plan legs: item 1 (waypoint): its altitude is AMSL and the mission has no origin" in err
    # an all-global mission needs no home on the vehicle, whatever its altitude frame
    from mission.mavlink_items import mission_to_wire

    items = mission_to_wire(load_mission(path))
    assert [(i.frame, i.z) for i in items[1:]] == [(6, 30.0), (5, 600.0)] and (items[0].x, items[0].y) == (0, 0)
    # with an origin the heights are right: 600 m AMSL over a 584.09 m home is 15.91 m up
    path.write_text(path.read_text().replace("items:", "origin: {lat_deg: -35.3632621, lon_deg: 149.1652374, "
                                             "alt_amsl_m: 584.09}\nitems:"))
    code, out, _ = run(capsys, "--json", "show", str(path))
    legs = json.loads(out)["legs"]
    assert code == 0 and legs[-1]["target_ned_m"][2] == pytest.approx(-15.91)


def test_origin_flag_never_silently_overrides_the_files_origin(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """docs/missions.md, "Uploading a local mission": the file's origin wins, then --origin, then the vehicle's home."""
    local = tmp_path / "anchored.yaml"
    local.write_text(Path(SQUARE).read_text().replace(
        "items:", "origin: {lat_deg: -35.3632621, lon_deg: 149.1652374, alt_amsl_m: 584.09}\nitems:", 1))
    other = "--origin=-35.0,149.0,500"
    # upload: refused before any connection is tried (nothing listens on the URL)
    code, _, err = run(capsys, "upload", str(local), other, "--connect", "tcp:127.0.0.1:9", "--heartbeat-timeout",
                       "0.2")
    assert code == 1 and "has its own origin -35.3632621,149.1652374,584.09, which --origin" in err
    assert "its local (north_m/east_m) items would move" in err and "--force-origin" in err
    # convert alike, and --force-origin re-anchors
    out = tmp_path / "moved.yaml"
    code, _, err = run(capsys, "convert", str(local), str(out), other)
    assert code == 1 and "has its own origin" in err and not out.exists()
    code, _, _ = run(capsys, "convert", str(local), str(out), other, "--force-origin")
    assert code == 0 and load_mission(out).origin.lat_deg == -35.0
    # the same origin again is no contradiction
    code, _, _ = run(capsys, "convert", str(local), str(out), "--origin=-35.3632621,149.1652374,584.09")
    assert code == 0 and load_mission(out).origin == load_mission(local).origin


@pytest.mark.parametrize("tty", [False, True])
def test_upload_progress_shows_the_final_count_once(tty: bool, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    from mission.cli_report import progress_printer

    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty)
    report = progress_printer(argparse.Namespace(json=False, quiet=False))
    for done in range(1, 7):  # what MissionClient.upload_items reports: every request, then the ACK
        report("upload", done, 6)
    report("upload", 6, 6)
    report("verify", 6, 6)
    err = capsys.readouterr().err
    assert err.count("upload: 6/6 items") == 1 and err.count("verify: 6/6 items") == 1


def test_download_to_an_unwritable_format_fails_before_connecting(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    import mission.cli_commands as cli_commands

    def no_vehicle(args: object) -> None:
        raise AssertionError("connected to the vehicle before checking the output format")

    monkeypatch.setattr(cli_commands, "_client", no_vehicle)
    code, _, err = run(capsys, "download", "--connect", "tcp:127.0.0.1:9", "-o", str(tmp_path / "x.plan"))
    assert code == 1 and "x.plan: writing plan files is not supported; write .yaml or .waypoints" in err


def test_the_readme_example_mission_validates_and_names_its_unexecuted_item(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """docs/missions.md, "The YAML format": the example an operator copies must load, plan, and say what is not
    flown."""
    readme = (REPO / "docs" / "missions.md").read_text()
    start = readme.index("# rl-supervisor mission, format version 1")
    example = tmp_path / "example.yaml"
    example.write_text(readme[start:readme.index("```", start)])
    code, out, err = run(capsys, "validate", str(example))
    assert code == 0 and "ok: 9 items" in out
    assert "MAV_CMD_DO_DIGICAM_CONTROL (203): camera" in err


def test_no_command_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in ([], ["--json"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2
        assert "mission: error: the following arguments are required: COMMAND" in capsys.readouterr().err


def test_written_files_get_the_permissions_of_a_plain_write(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    """convert, download and plot write through mkstemp (0600): the result must still be what the umask gives
    (a ground station's user reads it), and a file replaced keeps its own mode."""
    import os
    import stat

    old = os.umask(0o022)
    try:
        wpl, png = tmp_path / "sq.waypoints", tmp_path / "sq.png"
        assert run(capsys, "convert", SQUARE, str(wpl), "--origin=-35.3632621,149.1652374,584.09")[0] == 0
        assert run(capsys, "plot", SQUARE, "-o", str(png))[0] == 0
        assert stat.S_IMODE(wpl.stat().st_mode) == 0o644
        assert stat.S_IMODE(png.stat().st_mode) == 0o644
        wpl.chmod(0o640)
        assert run(capsys, "convert", SQUARE, str(wpl), "--origin=-35.3632621,149.1652374,584.09")[0] == 0
        assert stat.S_IMODE(wpl.stat().st_mode) == 0o640
    finally:
        os.umask(old)


def test_show_json_says_ok_like_every_other_subcommand(capsys: pytest.CaptureFixture[str]) -> None:
    """docs/missions.md: `--json` prints {"ok": true, …} on success."""
    code, out, _ = run(capsys, "--json", "show", SQUARE)
    assert code == 0 and json.loads(out)["ok"] is True


@pytest.mark.parametrize("spelling", [":", ","])
def test_a_serial_port_is_opened_as_one_in_either_spelling(spelling: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """`--connect /dev/ttyAMA0:921600` (the daemon's link.url form) is a serial port, as `/dev/ttyACM0,115200`
    (MAVProxy's) is; pymavlink's mavlink_connection alone would take the first for a UDP host named /dev/..."""
    import os
    import threading

    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega

    from mission.link import open_link

    def no_udp(*args: object, **kwargs: object) -> None:
        raise OSError(f"opened as UDP: {args[0]}")  # and never resolve a device name as a host

    monkeypatch.setattr(mavutil, "mavudp", no_udp)
    master, slave = os.openpty()
    autopilot = ardupilotmega.MAVLink(None, srcSystem=7, srcComponent=1)
    heartbeat = autopilot.heartbeat_encode(2, 3, 0x51, 0, 3).pack(autopilot)
    stop = threading.Event()

    def beat() -> None:  # what an autopilot on the other end of the cable sends, until we have heard it
        while not stop.wait(0.1):
            os.write(master, heartbeat)

    writer = threading.Thread(target=beat, daemon=True)
    writer.start()
    try:
        link = open_link(f"{os.ttyname(slave)}{spelling}57600", heartbeat_timeout_s=10)
        try:
            assert (link.target_system, int(link.conn.baud)) == (7, 57600)
        finally:
            link.close()
    finally:
        stop.set()
        writer.join()
        os.close(master)
        os.close(slave)


def test_a_southern_origin_needs_no_equals_sign(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`--origin -35.36,149.16,584` (what the `.waypoints` hint and an operator write), not only `--origin=...`:
    argparse alone takes the value for an option and fails with "expected one argument"."""
    wpl = tmp_path / "sq.waypoints"
    code, _, err = run(capsys, "convert", SQUARE, str(wpl), "--origin", "-35.3632621,149.1652374,584.09")
    assert code == 0, err
    assert load_mission(wpl).origin.lat_deg == pytest.approx(-35.3632621)
