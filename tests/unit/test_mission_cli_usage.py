"""The `mission` CLI as an operator uses it."""

from __future__ import annotations

from pathlib import Path

import pytest

from mission.cli import main

LANGLEY = str(Path(__file__).resolve().parents[2] / "mission" / "examples" / "langley.yaml")


def test_plot_titles_the_box_the_legs_were_planned_with(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """`mission plot --box 10` planned 10 m legs but titled the picture 'bounding box 20 m' (the file's)."""
    from matplotlib.figure import Figure

    titles: list[str] = []
    savefig = Figure.savefig

    def record(fig: Figure, *args: object, **kwargs: object) -> None:
        titles.append(fig._suptitle.get_text())
        savefig(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    assert main(["plot", LANGLEY, "--box", "10", "-o", str(tmp_path / "l.png")]) == 0
    assert "128 legs" in capsys.readouterr().out
    assert len(titles) == 1 and "bounding box 10 m, longest leg" in titles[0]


_NO_HOME = ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"  # home 0/0: "no home yet", as ArduPilot sends it
            "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\n2\t0\t3\t16\t0\t0\t0\t0\t-35.3631\t149.1652\t10\t1\n")


def test_convert_local_without_a_home_names_the_file_the_item_and_the_remedy(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """It said only 'waypoint: a lat/lon item needs a mission origin to become local NED'."""
    src, out = tmp_path / "nohome.waypoints", tmp_path / "local.yaml"
    src.write_text(_NO_HOME)
    assert main(["convert", str(src), str(out), "--local"]) == 1
    err = capsys.readouterr().err
    assert err == (f"mission: error: {src}: --local: seq 2 (waypoint) is at lat/lon and the mission has no origin "
                   "(home) to place it north/east of; pass --origin LAT,LON,ALT_AMSL (home) to convert it about\n")
    assert not out.exists()
    assert main(["convert", str(src), str(out), "--local", "--origin", "-35.3632,149.1652,584"]) == 0


def test_download_local_from_a_vehicle_without_home_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    import mission.cli_commands as cli_commands
    from mission.gcs_formats import loads_waypoints
    from mission.link import VehicleLink
    from mission.mavlink_items import mission_to_wire

    items = mission_to_wire(loads_waypoints(_NO_HOME))  # seq 0 zeros: ArduPilot before it has a home

    class Client:
        def download_items(self) -> list:
            return items

    link = VehicleLink(None, 1, 1)
    monkeypatch.setattr(cli_commands, "_client", lambda args: (link, Client()))
    out = tmp_path / "v.yaml"
    assert main(["download", "--local", "--connect", "tcp:127.0.0.1:9", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("mission: error: system 1: --local: seq 2 (waypoint) is at lat/lon and the mission has no "
                          "origin (home)") and "download without --local" in err
    assert not out.exists()


@pytest.mark.parametrize(("argv", "error"), [
    (["--json", "show", LANGLEY, "--box", "0.5"], "mission show: argument --box: expected a box of at least 1 m"),
    (["show", LANGLEY, "--json", "--speed", "fast"], "mission show: argument --speed: expected a number, got 'fast'"),
    (["--json"], "mission: the following arguments are required: COMMAND"),
])
def test_a_usage_error_under_json_is_still_one_json_object_on_stdout(argv: list[str], error: str,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A script reading `mission --json ...` got an empty stdout for a usage error (only argparse's text on stderr)."""
    import json

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    captured = capsys.readouterr()
    assert exit_info.value.code == 2 and "usage: mission" in captured.err
    reply = json.loads(captured.out)
    assert reply["ok"] is False and reply["error"].startswith(error)


def test_a_usage_error_without_json_prints_nothing_on_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["show", LANGLEY, "--box", "0.5"])
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize(("flag", "value", "message"), [
    ("--retries", "-1", "argument --retries: expected a whole number >= 0, got '-1'"),
    ("--source-system", "300", "argument --source-system: expected an id 1..255"),
    ("--source-component", "0", "argument --source-component: expected an id 1..255"),
    ("--target-system", "256", "argument --target-system: expected an id 1..255"),
])
def test_link_options_out_of_range_are_usage_errors_before_connecting(
        flag: str, value: str, message: str, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """--retries -1 waited for the vehicle and then failed 'internal error (ValueError)'; --source-system 300 gave
    'internal error (error): ubyte format requires 0 <= number <= 255'."""
    import mission.cli_commands as cli_commands

    def no_vehicle(args: object) -> None:
        raise AssertionError("connected to the vehicle with a bad option")

    monkeypatch.setattr(cli_commands, "_client", no_vehicle)
    with pytest.raises(SystemExit) as exit_info:
        main(["clear", "--connect", "udpout:127.0.0.1:9", flag, value])
    assert exit_info.value.code == 2 and f"mission clear: error: {message}" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["missing/v.yaml", "file.txt/v.yaml"])
def test_download_into_a_directory_that_is_not_there_fails_before_connecting(
        where: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """It downloaded the whole mission first and only then failed to write it."""
    import mission.cli_commands as cli_commands

    def no_vehicle(args: object) -> None:
        raise AssertionError("connected to the vehicle although the output cannot be written")

    (tmp_path / "file.txt").write_text("x")
    monkeypatch.setattr(cli_commands, "_client", no_vehicle)
    out = tmp_path / where
    assert main(["download", "--connect", "tcp:127.0.0.1:9", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"mission: error: {out}: cannot write: directory {out.parent} ")
    assert ("does not exist" if where.startswith("missing") else "is not a directory") in err


def test_json_output_carries_the_notes_printed_on_stderr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A script reading `--json` never saw the notes (a plan's geofence left behind, items not executed, values
    ArduCopter will not keep): they went to stderr only. They are now also its "notes" list."""
    import json

    plan = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "geoFence": {"circles": [], "polygons": [{"inclusion": True, "polygon": [[0, 0], [0, 1], [1, 1]]}]},
            "rallyPoints": {"points": []},
            "mission": {"version": 2, "plannedHomePosition": [-35.3632621, 149.1652374, 584.09], "items": [
                {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
                 "params": [2.5, 0, 0, None, -35.3631, 149.1652, 10]},
                {"type": "SimpleItem", "command": 203, "frame": 2, "autoContinue": True,
                 "params": [0, 0, 0, 0, 1, 0, 0]}]}}
    path = tmp_path / "fenced.plan"
    path.write_text(json.dumps(plan))
    for argv in (["--json", "validate", str(path)], ["--json", "show", str(path)],
                 ["--json", "convert", str(path), str(tmp_path / "out.waypoints")]):
        assert main(argv) == 0
        out, err = capsys.readouterr()
        notes = json.loads(out)["notes"]
        assert [f"mission: note: {n}" for n in notes] == err.splitlines()
        assert len(notes) == 3 and all(n.startswith(f"{path}: ") for n in notes)
        assert "a geofence (1 polygon, 0 circles)" in notes[0] and "not executed by the supervisor" in notes[1]
        assert "param1 2.5 -> 2 (hold time" in notes[2]
    assert main(["--json", "validate", LANGLEY]) == 0
    assert json.loads(capsys.readouterr().out)["notes"] == []


def test_convert_to_waypoints_names_the_settings_it_cannot_write(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """A .waypoints file holds MAVLink items only: a YAML mission's name, bounding box, cruise speed and capture
    radius were dropped without a word (converted back, the mission planned 20 m legs instead of 10 m)."""
    src = tmp_path / "m.yaml"
    src.write_text("version: 1\nname: field-7\norigin: {lat_deg: -35.36, lon_deg: 149.16, alt_amsl_m: 584}\n"
                   "settings: {bounding_box_m: 10, speed_mps: 2, default_alt_m: 30}\n"
                   "items:\n  - {type: waypoint, north_m: 30, east_m: 0}\n")
    out = tmp_path / "m.waypoints"
    assert main(["convert", str(src), str(out)]) == 0
    err = capsys.readouterr().err
    assert err == (f"mission: note: {out}: a .waypoints file holds only the items, so name 'field-7', "
                   "bounding_box_m 10, speed_mps 2 are not written (reading it back gives the defaults)\n")
    assert main(["convert", LANGLEY, str(tmp_path / "back.yaml")]) == 0  # to YAML: everything kept, no note
    assert capsys.readouterr().err == ""
