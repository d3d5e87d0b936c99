"""Broken mission files: each is refused with a specific MissionError, never another exception.

The corpus is generated here (so nothing binary lives in the repository); the hypothesis fuzz tests throw
random bytes, random text and random YAML structures at the readers.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission.formats import load_mission, loads_mission
from mission.model import Mission, MissionError

VALID = "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 2, alt_m: 10}\n"

YAML_CASES = [
    # (name, text, expected message fragment)
    ("wrong type for a coordinate", "version: 1\nitems:\n  - {type: waypoint, north_m: ten, east_m: 0}\n",
     "b.yaml:3:31: items[0].north_m: expected a number, got text 'ten'"),
    ("boolean as a number", "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: true}\n",
     "items[0].east_m: expected a number, got boolean true"),
    ("items not a list", "version: 1\nitems: {type: rtl}\n", "b.yaml:2:8: items: expected an array, got a mapping"),
    ("missing items", "version: 1\nname: x\n", "b.yaml:1:1: missing required field 'items'"),
    ("missing version", "items: [{type: rtl}]\n", "missing required field 'version'"),
    ("missing type", "version: 1\nitems:\n  - {north_m: 1, east_m: 2}\n",
     "b.yaml:3:5: items[0]: missing required field 'type'"),
    ("unknown type", "version: 1\nitems:\n  - {type: jump}\n", "items[0].type: expected one of waypoint"),
    ("unknown field", "version: 1\nitems:\n  - {type: rtl, colour: red}\n",
     "b.yaml:3:17: items[0].colour: unknown field"),
    ("north without east", "version: 1\nitems:\n  - {type: waypoint, north_m: 1}\n", "'north_m' needs 'east_m' too"),
    ("NaN", "version: 1\nitems:\n  - {type: waypoint, north_m: .nan, east_m: 0}\n",
     "items[0].north_m: expected a finite number, got nan"),
    ("infinity", "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 0, alt_m: .inf}\n",
     "items[0].alt_m: expected a finite number, got inf"),
    ("latitude out of range", "version: 1\nitems:\n  - {type: waypoint, lat_deg: 95, lon_deg: 0}\n",
     "items[0].lat_deg: expected a number <= 90, got number 95"),
    ("longitude out of range", "version: 1\nitems:\n  - {type: waypoint, lat_deg: 45, lon_deg: -190}\n",
     "items[0].lon_deg: expected a number >= -180, got number -190"),
    ("origin out of range", "version: 1\norigin: {lat_deg: -91, lon_deg: 0, alt_amsl_m: 0}\nitems: [{type: rtl}]\n",
     "b.yaml:2:19: origin.lat_deg: expected a number >= -90"),
    ("negative hold", "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 0, hold_s: -2}\n",
     "items[0].hold_s: expected a number >= 0, got number -2"),
    ("zero speed", "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 0, speed_mps: 0}\n",
     "items[0].speed_mps: expected a number > 0, got number 0"),
    ("bad box", "version: 1\nsettings: {bounding_box_m: -20}\nitems: [{type: rtl}]\n",
     "settings.bounding_box_m: expected a number >= 1.0"),
    ("tiny box", "version: 1\nsettings: {bounding_box_m: 0.0001}\nitems: [{type: rtl}]\n",
     "settings.bounding_box_m: expected a number >= 1.0, got number 0.0001"),
    ("empty mission", "version: 1\nitems: []\n", "items: expected at least 1 item(s), got none"),
    ("empty file", "", "the file is empty"),
    ("only a comment", "# nothing\n", "the file is empty"),
    ("a list at the top", "- 1\n- 2\n", "expected a mapping with 'version' and 'items', got a list of 2"),
    ("a scalar at the top", "hello\n", "expected a mapping with 'version' and 'items', got text 'hello'"),
    ("wrong version", "version: 3\nitems: [{type: rtl}]\n", "version: expected 1, got number 3"),
    ("duplicate key", "version: 1\nitems: [{type: rtl}]\nitems: [{type: land}]\n",
     "b.yaml:3:1: items: duplicate key 'items'"),
    ("broken syntax", "version: 1\nitems: [{type: rtl}\n", "b.yaml:3:1: not valid YAML"),
    ("tab indentation", "version: 1\nitems:\n\t- {type: rtl}\n", "not valid YAML"),
    ("local item with amsl", "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 1, alt_frame: amsl}\n",
     "b.yaml:3:5: items[0]: local items (north_m/east_m) take alt_m as height above home"),
    ("both positions", "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 1, lat_deg: 1, lon_deg: 1}\n",
     "give either north_m/east_m or lat_deg/lon_deg, not both"),
    ("waypoint without a position", "version: 1\nitems:\n  - {type: waypoint, alt_m: null}\n",
     "b.yaml:3:5: items[0]: waypoint needs a position or at least alt_m"),
    ("rtl with an altitude", "version: 1\nitems:\n  - {type: rtl, alt_m: 30}\n", "rtl takes no position or altitude"),
    ("takeoff without altitude", "version: 1\nitems:\n  - {type: takeoff, alt_m: null}\n",
     "takeoff needs a position or at least alt_m"),
    ("loiter_turns without turns", "version: 1\nitems:\n  - {type: loiter_turns}\n", "(loiter_turns) needs turns"),
    ("a date", "version: 1\nname: 2024-01-01\nitems: [{type: rtl}]\n", "name: expected a string or null"),
    ("alias bomb", "a: &a [1,1,1,1,1,1,1,1,1]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\n"
     "d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]\ne: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]\nf: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]\n"
     "g: [*f,*f,*f,*f,*f,*f,*f,*f,*f]\n", "more than 300000 nodes"),
    ("python tag", "version: 1\nitems: !!python/object:os.system [ls]\n",
     "b.yaml:2:8: items: unsupported YAML tag tag:yaml.org,2002:python/object:os.system"),
    ("custom tag", "version: !secret 1\nitems: [{type: rtl}]\n", "version: unsupported YAML tag !secret"),
    ("two documents", "version: 1\nitems: [{type: rtl}]\n---\nversion: 1\n", "more than one YAML document"),
    ("unknown alias", "version: *v\nitems: [{type: rtl}]\n", "b.yaml:1:10: version: unknown alias *v"),
    ("list as a key", "version: 1\n? [1, 2]\n: 3\nitems: [{type: rtl}]\n", "mapping keys must be plain words"),
]


@pytest.mark.parametrize(("name", "text", "message"), YAML_CASES, ids=[c[0] for c in YAML_CASES])
def test_bad_yaml_is_refused_with_a_specific_message(name: str, text: str, message: str) -> None:
    with pytest.raises(MissionError) as info:
        loads_mission(text.encode(), "b.yaml")
    assert message in str(info.value)
    assert "\n" not in str(info.value)


ENCODING_CASES = [
    ("UTF-16 with BOM", VALID.encode("utf-16"), "file is UTF-16 encoded; save it as UTF-8"),
    ("UTF-16 without BOM", VALID.encode("utf-16-le"), "file is UTF-16 encoded"),
    ("Latin-1", "version: 1\nname: Montréal\nitems: [{type: rtl}]\n".encode("latin-1"),
     "b.yaml:2: not UTF-8 (byte b'\\xe9' at offset 22); it looks like Latin-1/Windows-1252 text"),
    ("binary junk", bytes(range(256)) * 4, "binary data (NUL bytes)"),
    ("PNG header", b"\x89PNG\r\n\x1a\n" + b"\x00" * 20, "binary data"),
    ("control characters", b"version: 1\x07\nitems: []\n", "binary data (control character"),
    ("random high bytes", bytes([0x80, 0x81, 0xFE, 0x90]) * 30, "not UTF-8"),
]


@pytest.mark.parametrize(("name", "data", "message"), ENCODING_CASES, ids=[c[0] for c in ENCODING_CASES])
def test_wrong_encodings_are_refused(name: str, data: bytes, message: str) -> None:
    for source in ("b.yaml", "b.plan", "b.waypoints"):
        with pytest.raises(MissionError) as info:
            loads_mission(data, source)
        assert message.replace("b.yaml", source) in str(info.value)


def test_utf8_bom_is_accepted() -> None:
    assert loads_mission(b"\xef\xbb\xbf" + VALID.encode(), "b.yaml").items


def test_100000_items_are_refused_quickly(tmp_path: Path) -> None:
    """ArduPilot's mission storage is finite; files beyond MAX_ITEMS (10 000) are refused, fast."""
    line = "  - {type: waypoint, north_m: 1, east_m: 2, alt_m: 10}\n"
    cases = {
        "big.yaml": "version: 1\nitems:\n" + line * 100_000,
        "big.waypoints": "QGC WPL 110\n" + "".join(f"{i}\t0\t3\t16\t0\t0\t0\t0\t-35.1\t149.1\t10\t1\n"
                                                   for i in range(100_000)),
        "big.plan": json.dumps({"fileType": "Plan", "version": 1, "mission": {
            "version": 2, "plannedHomePosition": [-35.1, 149.1, 500],
            "items": [{"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
                       "params": [0, 0, 0, None, -35.1, 149.1, 10]}] * 100_000}}),
    }
    for name, text in cases.items():
        path = tmp_path / name
        path.write_text(text)
        start = time.perf_counter()
        # the JSON one is 12 MB and hits the file-size limit first
        with pytest.raises(MissionError, match="at most 10000 are supported|mission files over 8388608 bytes"):
            load_mission(path)
        elapsed = time.perf_counter() - start
        print(f"{name}: {path.stat().st_size / 1e6:.1f} MB refused in {elapsed:.2f} s")


def test_oversized_file_is_refused_before_reading(tmp_path: Path) -> None:
    path = tmp_path / "huge.yaml"
    with open(path, "wb") as f:
        f.truncate(9 * 1024 * 1024)
    with pytest.raises(MissionError, match="mission files over 8388608 bytes are refused"):
        load_mission(path)


def test_unreadable_paths() -> None:
    with pytest.raises(MissionError, match="cannot read: No such file"):
        load_mission("/nonexistent/mission.yaml")
    with pytest.raises(MissionError, match="is a directory"):
        load_mission(Path(__file__).parent)
    with pytest.raises(MissionError, match="unknown mission file type '.exe'"):
        loads_mission(b"MZ", "x.exe")


PLAN_CASES = [
    ("not JSON", "{\"fileType\": \"Plan\",", "b.plan:1:21: not valid JSON"),
    ("NaN in JSON", '{"fileType": "Plan", "x": NaN}', "NaN is not a number JSON allows"),
    ("not a plan", '{"hello": 1}', "not a QGroundControl plan"),
    ("old plan version", '{"fileType": "Plan", "version": 1, "mission": {"version": 1}}',
     "mission.version 1 is not supported"),
    ("no home", '{"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": []}}',
     "plannedHomePosition: expected [lat, lon, alt AMSL]"),
    ("no items", '{"fileType": "Plan", "version": 1, "mission": {"version": 2, "plannedHomePosition": [1, 2, 3], '
     '"items": []}}', "the plan has no mission items"),
    ("params wrong", '{"fileType": "Plan", "version": 1, "mission": {"version": 2, "plannedHomePosition": [1, 2, 3], '
     '"items": [{"type": "SimpleItem", "command": 16, "frame": 3, "params": [1, 2]}]}}',
     "mission.items[0].params: expected a list of 7 numbers"),
    ("string command", '{"fileType": "Plan", "version": 1, "mission": {"version": 2, "plannedHomePosition": [1, 2, 3],'
     ' "items": [{"type": "SimpleItem", "command": "16", "frame": 3, "params": [0,0,0,0,1,2,3]}]}}',
     "mission.items[0].command: expected an integer, got '16'"),
    ("lat out of range", '{"fileType": "Plan", "version": 1, "mission": {"version": 2, "plannedHomePosition": [1, 2, '
     '3], "items": [{"type": "SimpleItem", "command": 16, "frame": 3, "params": [0,0,0,null,100,2,3]}]}}',
     "mission item seq 1: waypoint: latitude 100.0 deg is outside [-90, 90]"),
    ("home out of range", '{"fileType": "Plan", "version": 1, "mission": {"version": 2, "plannedHomePosition": [1, 200,'
     ' 3], "items": [{"type": "SimpleItem", "command": 20, "frame": 2, "params": [0,0,0,0,0,0,0]}]}}',
     "seq 0 (home): origin: longitude 200.0 deg is outside [-180, 180]"),
]


@pytest.mark.parametrize(("name", "text", "message"), PLAN_CASES, ids=[c[0] for c in PLAN_CASES])
def test_bad_plan_files(name: str, text: str, message: str) -> None:
    with pytest.raises(MissionError) as info:
        loads_mission(text.encode(), "b.plan")
    assert message in str(info.value)


WPL_CASES = [
    ("no header", "0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "b.waypoints:1: expected the header 'QGC WPL 110'"),
    ("old version", "QGC WPL 100\n", "expected the header 'QGC WPL 110', got 'QGC WPL 100'"),
    ("header only", "QGC WPL 110\n", "no items after the header"),
    ("home only", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "only the home item"),
    ("short line", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\n", "b.waypoints:2: expected 12 tab-separated fields"),
    ("text in a number", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\tnorth\t2\t3\t1\n",
     "b.waypoints:2: field 9: expected a number, got 'north'"),
    ("float index", "QGC WPL 110\n0.5\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "expected an integer, got '0.5'"),
    ("gap in indices", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n2\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n",
     "b.waypoints:3: item index 2, expected 1"),
    ("nan latitude", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n1\t0\t3\t16\t0\t0\t0\t0\tnan\t2\t3\t1\n",
     "b.waypoints: item 1: x/latitude is not a finite number: nan"),
    ("terrain frame", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n1\t0\t10\t16\t0\t0\t0\t0\t1\t2\t3\t1\n",
     "MAV_CMD_NAV_WAYPOINT (16) in frame 10 (altitude above terrain) cannot be flown"),
    ("unsupported command", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n1\t0\t3\t218\t0\t0\t0\t0\t0\t0\t0\t1\n",
     "MAV_CMD_DO_AUX_FUNCTION (218) is not supported"),
]


@pytest.mark.parametrize(("name", "text", "message"), WPL_CASES, ids=[c[0] for c in WPL_CASES])
def test_bad_waypoints_files(name: str, text: str, message: str) -> None:
    with pytest.raises(MissionError) as info:
        loads_mission(text.encode(), "b.waypoints")
    assert message in str(info.value)


# --- fuzz ----------------------------------------------------------------------------------------------------

def _only_mission_errors(data: bytes | str, source: str) -> None:
    try:
        mission = loads_mission(data, source)
    except MissionError as exc:
        assert str(exc) and "\n" not in str(exc)
    else:
        assert isinstance(mission, Mission) and mission.items


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_fuzz_random_bytes(data: bytes) -> None:
    for source in ("f.yaml", "f.plan", "f.waypoints"):
        _only_mission_errors(data, source)


@settings(max_examples=150, deadline=None)
@given(st.text(alphabet=st.sampled_from(list("version: 1\nitems:-{}[],type waypoint north_m east_m 0.5 .nan&*!#'\"\t")),
               max_size=200))
def test_fuzz_yaml_like_text(text: str) -> None:
    _only_mission_errors(text, "f.yaml")


_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                     st.text(max_size=8), st.sampled_from(["waypoint", "takeoff", "rtl", "relative", "amsl"]))
_keys = st.sampled_from(["version", "items", "type", "north_m", "east_m", "alt_m", "lat_deg", "lon_deg",
                         "alt_frame", "hold_s", "speed_mps", "settings", "origin", "turns", "name", "x"])
_trees = st.recursive(_scalars, lambda children: st.one_of(st.lists(children, max_size=4),
                                                          st.dictionaries(_keys, children, max_size=5)),
                      max_leaves=20)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(_keys, _trees, max_size=5), st.lists(st.dictionaries(_keys, _trees, max_size=6), max_size=4))
def test_fuzz_yaml_structures(top: dict, items: list) -> None:
    """Random mission-shaped documents: valid ones load, everything else is a MissionError."""
    doc = dict(top)
    doc.setdefault("version", 1)
    doc["items"] = items
    _only_mission_errors(yaml.safe_dump(doc), "f.yaml")


def test_the_first_problem_in_file_order_is_reported() -> None:
    text = ("version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 2}\n"
            "  - {type: waypoint, north_m: x, east_m: 2}\n  - {type: waypoint, lat_deg: 99, lon_deg: 2}\nbogus: 1\n")
    expected = ["b.yaml:4:31: items[1].north_m: expected a number, got text 'x'",
                "b.yaml:5:31: items[2].lat_deg: expected a number <= 90, got number 99",
                "b.yaml:6:1: bogus: unknown field"]
    for message in expected:  # fix one problem after the other, as an operator would
        with pytest.raises(MissionError) as info:
            loads_mission(text, "b.yaml")
        assert str(info.value).startswith(message)
        text = text.replace("north_m: x", "north_m: 3") if "north_m" in message else text.replace("99", "9")


def test_a_deeply_nested_plan_is_a_format_error_naming_the_file(tmp_path) -> None:
    from mission.cli import main

    path = tmp_path / "deep.plan"
    path.write_text("[" * 100_000)
    with pytest.raises(MissionError, match=r"deep.plan: not a QGroundControl plan: JSON nesting too deep"):
        load_mission(path)
    assert main(["validate", str(path)]) == 1


def test_a_tiny_box_is_refused_quickly_naming_the_box_and_the_path_length(capsys) -> None:
    from mission.cli import main
    from mission.legs import MAX_LEGS, mission_legs, plan_legs

    langley = str(Path(__file__).resolve().parents[2] / "mission" / "examples" / "langley.yaml")
    start = time.perf_counter()
    with pytest.raises(MissionError, match=r"a bounding box of 0.0001 m splits the 1240.0 m path into 1.24e\+07 "
                                           r"legs; at most 100000 are planned: use a box of at least 0.0124 m"):
        mission_legs(load_mission(langley), box_m=0.0001)
    assert time.perf_counter() - start < 1.0
    with pytest.raises(MissionError, match="legs; at most"):
        plan_legs([[0, 0, 0], [1e6, 0, 0]], 1e-300)
    assert len(plan_legs([[0, 0, 0], [MAX_LEGS, 0, 0]], 1.0)) == MAX_LEGS  # the limit itself still plans
    with pytest.raises(SystemExit) as info:
        main(["validate", langley, "--box", "0.0001"])
    assert info.value.code == 2 and "expected a box of at least 1 m" in capsys.readouterr().err


# --- numbers MAVLink cannot carry, speeds and frames a file gets wrong (issue 17, defect 8) ---------------------

def _plan(items: list, **mission: object) -> str:
    return json.dumps({"fileType": "Plan", "version": 1, "mission": {
        "version": 2, "plannedHomePosition": [-35.36, 149.16, 584.0], "items": items, **mission}})


def _simple(params: list, command: int = 16, frame: int = 3) -> dict:
    return {"type": "SimpleItem", "command": command, "frame": frame, "params": params, "autoContinue": True}


_WP = _simple([0, 0, 0, None, -35.36, 149.16, 10])
_HUGE = int("9" * 400)

OVERFLOW_CASES = [
    ("alt 1e308", "b.yaml", "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 2, alt_m: 1e308}\n",
     "b.yaml:3:52: items[0].alt_m: 1e+308 is not a finite number MAVLink can carry (float32"),
    ("north 1e308", "b.yaml", "version: 1\nitems:\n  - {type: takeoff, alt_m: 10}\n"
     "  - {type: waypoint, north_m: 1e308, east_m: 2, alt_m: 10}\n",
     "b.yaml:4:31: items[1].north_m: 1e+308 is not a finite number MAVLink can carry (float32"),
    ("400-digit yaml integer", "b.yaml", f"version: 1\nitems:\n  - {{type: waypoint, lat_deg: 1, lon_deg: 2, "
     f"alt_m: {_HUGE}}}\n", "b.yaml:3:53: items[0].alt_m: 999"),
    ("alt beyond ArduPilot's int32 cm", "b.yaml", "version: 1\nitems:\n  - {type: waypoint, north_m: 1, east_m: 2, "
     "alt_m: 1e30}\n", "items[0]: waypoint.alt_m: 1e+30 m is not an altitude ArduPilot can store"),
    ("north far beyond a local frame", "b.yaml", "version: 1\nitems:\n  - {type: waypoint, north_m: 1e30, "
     "east_m: 2}\n", "items[0]: waypoint.north_m: 1e+30 m from home is not a local position"),
    ("400-digit plan altitude", "b.plan", _plan([_simple([0, 0, 0, None, -35.36, 149.16, _HUGE])]),
     "b.plan: mission.items[0].params[6]: 999"),
    ("400-digit plan hold", "b.plan", _plan([_simple([_HUGE, 0, 0, None, -35.36, 149.16, 10])]),
     "b.plan: mission.items[0].params[0]: 999"),
    ("400-digit plan home", "b.plan", _plan([_WP]).replace("584.0", str(_HUGE)),
     "b.plan: mission.plannedHomePosition: expected [lat, lon, alt AMSL]"),
    ("plan param beyond float32", "b.plan", _plan([_simple([1e39, 0, 0, None, -35.36, 149.16, 10])]),
     "b.plan: mission.items[0].params[0]: 1e+39 is not a finite number MAVLink can carry"),
    ("plan command beyond uint16", "b.plan", _plan([_simple([0] * 7, command=70000)]),
     "b.plan: mission.items[0].command: 70000 does not fit MAVLink's command field (0..65535)"),
    ("plan frame beyond uint8", "b.plan", _plan([_simple([0] * 7, frame=_HUGE)]),
     "b.plan: mission.items[0].frame: 999"),
    ("hoverSpeed 0", "b.plan", _plan([_WP], hoverSpeed=0), "b.plan: mission.hoverSpeed: expected a speed > 0 in m/s"),
    ("hoverSpeed negative", "b.plan", _plan([_WP], hoverSpeed=-3), "b.plan: mission.hoverSpeed: expected a speed > 0"),
    ("hoverSpeed text", "b.plan", _plan([_WP], hoverSpeed="fast"), "mission.hoverSpeed: expected a speed > 0 in m/s, "
     "got 'fast'"),
    ("hoverSpeed null", "b.plan", _plan([_WP], hoverSpeed=None), "mission.hoverSpeed: expected a speed > 0"),
    ("hoverSpeed huge", "b.plan", _plan([_WP], hoverSpeed=_HUGE), "mission.hoverSpeed: expected a speed > 0"),
    ("cruiseSpeed 0", "b.plan", _plan([_WP], cruiseSpeed=0), "b.plan: mission.cruiseSpeed: expected a speed > 0"),
    ("cruiseSpeed text", "b.plan", _plan([_WP], cruiseSpeed="15"), "b.plan: mission.cruiseSpeed: expected a speed"),
    ("DO item in frame 99", "b.plan", _plan([_WP, _simple([0, 1, 0, 0, 0, 0, 0], command=183, frame=99)]),
     "b.plan: mission item seq 2: command: frame 99 is not a mission frame ArduPilot takes for MAV_CMD_DO_SET_SERVO"),
    ("DO item in a body frame", "b.plan", _plan([_WP, _simple([0, 1, 0, 0, 0, 0, 0], command=183, frame=8)]),
     "frame 8 is not a mission frame ArduPilot takes"),
    ("yaml DO item in frame 99", "b.yaml", "version: 1\nitems:\n  - {type: takeoff, alt_m: 5}\n"
     "  - {type: command, command: 183, frame: 99, params: [0, 1, 0, 0, 0, 0, 0]}\n",
     "b.yaml:4:5: items[1]: command: frame 99 is not a mission frame ArduPilot takes"),
    ("waypoints hold beyond float32", "b.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n"
     "1\t0\t3\t16\t1e39\t0\t0\t0\t1\t2\t3\t1\n",
     "b.waypoints: item 1: MAV_CMD_NAV_WAYPOINT (16) param1: 1e+39 is not a finite number"),
    ("waypoints command beyond uint16", "b.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n"
     "1\t0\t3\t99999\t0\t0\t0\t0\t1\t2\t3\t1\n", "b.waypoints: item 1: command 99999 is not a MAV_CMD number"),
    ("waypoints DO item in frame 99", "b.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n"
     "1\t0\t99\t183\t0\t1\t0\t0\t0\t0\t0\t1\n", "b.waypoints: item 1: command: frame 99 is not a mission frame"),
]


@pytest.mark.parametrize(("name", "source", "text", "message"), OVERFLOW_CASES, ids=[c[0] for c in OVERFLOW_CASES])
def test_values_mavlink_cannot_carry_are_refused_naming_file_and_field(name: str, source: str, text: str,
                                                                       message: str) -> None:
    with pytest.raises(MissionError) as info:
        loads_mission(text.encode(), source)
    assert message in str(info.value)
    assert "\n" not in str(info.value) and len(str(info.value)) < 400


def test_a_plan_without_speeds_keeps_the_default_and_a_good_hover_speed_is_kept() -> None:
    assert loads_mission(_plan([_WP]), "b.plan").settings.speed_mps == 3.0
    assert loads_mission(_plan([_WP], hoverSpeed=5, cruiseSpeed=15), "b.plan").settings.speed_mps == 5.0


@pytest.mark.parametrize(("name", "source", "text", "message"), OVERFLOW_CASES[:3] + OVERFLOW_CASES[5:6]
                         + OVERFLOW_CASES[11:12] + OVERFLOW_CASES[18:19],
                         ids=[c[0] for c in OVERFLOW_CASES[:3] + OVERFLOW_CASES[5:6] + OVERFLOW_CASES[11:12]
                              + OVERFLOW_CASES[18:19]])
def test_cli_refuses_them_in_one_line_before_touching_the_vehicle(tmp_path: Path, capsys, name: str, source: str,
                                                                   text: str, message: str) -> None:
    """`mission validate` and `mission upload` exit 1 with one line naming the file; nothing reaches the link."""
    import socket

    from mission.cli import main

    path = tmp_path / source
    path.write_text(text)
    assert main(["validate", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"mission: error: {path}") and "internal error" not in err
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        vehicle.setblocking(False)
        port = vehicle.getsockname()[1]
        assert main(["upload", str(path), "--connect", f"udpout:127.0.0.1:{port}", "--heartbeat-timeout", "0.5"]) == 1
        with pytest.raises(BlockingIOError):
            vehicle.recv(65536)  # not one datagram was sent
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message.split(": ")[-1][:20] in err and "internal error" not in err
