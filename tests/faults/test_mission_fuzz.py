"""Probe: a few hundred mission files mutated from the examples, each with one value no MAVLink vehicle can take.

Every mutant sets one field the mission model carries (a position, an altitude, a hold, a speed, a DO item's frame
or params, a plan's hoverSpeed) to a value that is wrong whatever the rest of the file says: beyond float32, a
400-digit integer, NaN, infinity, text, a boolean, a non-positive speed, a frame or command beyond its field. Each
must be refused by validation in-process: a MissionError of one line that names the file, never another exception,
and the CLI's ``mission validate`` / ``mission upload`` exit 1 with that line before any datagram leaves.
Seeded (random.Random), bounded (MUTANTS per format), no network beyond one loopback UDP socket.
"""

from __future__ import annotations

import copy
import json
import random
import socket
from pathlib import Path

import pytest
import yaml

from mission.cli import main
from mission.formats import dumps_mission, load_mission, loads_mission
from mission.mavlink_items import mission_to_wire
from mission.model import ItemKind, MissionError, MissionItem, Origin

EXAMPLES = Path(__file__).resolve().parents[2] / "mission" / "examples"
HOME = Origin(-35.3632621, 149.1652374, 584.09)
MUTANTS = 120  # per format: 360 files in all
HUGE = int("9" * 400)

#: Wrong for any number the model carries (the first four are numbers that do not fit a float32 field).
BAD_NUMBERS: list[object] = [1e308, -1e308, 1e39, HUGE, -HUGE, float("nan"), float("inf"), "ten", True]
#: Wrong only for a speed, a radius (> 0 fields).
BAD_POSITIVE: list[object] = [0, -1, -1e-9]


def _base_missions() -> list:
    out = []
    for name in ("square.yaml", "langley.yaml"):
        mission = load_mission(EXAMPLES / name)
        # a DO item and a speed, so that their fields get mutated too
        items = list(mission.items)
        items.insert(2, MissionItem(ItemKind.COMMAND, command=183, frame=2, params=(9, 1500, 0, 0, 0, 0, 0)))
        items[3] = MissionItem.from_local_ned(ItemKind.WAYPOINT, items[3].ned_m, speed_mps=2.0, hold_s=1.0)
        out.append((name.removesuffix(".yaml"), type(mission)(items=items, origin=HOME, settings=mission.settings,
                                                               name=mission.name)))
    return out


def _yaml_mutants(rng: random.Random) -> list[tuple[str, str]]:
    out = []
    for _ in range(MUTANTS):
        stem, mission = rng.choice(_base_missions())
        doc = yaml.safe_load(dumps_mission(mission, "yaml"))
        item = rng.choice(doc["items"])
        if item["type"] == "command":
            if rng.random() < 0.5:
                item["frame"] = rng.choice([99, 1, 8, 12, 256, -1, HUGE])
            else:
                item["params"][rng.randrange(7)] = rng.choice(BAD_NUMBERS)
        else:
            fields = [k for k in item if k not in ("type", "alt_frame")]
            field = rng.choice(fields + ["hold_s", "speed_mps"] if item["type"] == "waypoint" else fields)
            bad = BAD_NUMBERS + (BAD_POSITIVE if field == "speed_mps" else [])
            item[field] = rng.choice(bad)
        if rng.random() < 0.1:
            doc["settings"][rng.choice(list(doc["settings"]))] = rng.choice(BAD_NUMBERS)
        out.append((f"{stem}.yaml", yaml.safe_dump(doc, sort_keys=False)))
    return out


def _plan_of(mission) -> dict:
    wire = mission_to_wire(mission, upload=False)
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl", "mission": {
        "version": 2, "plannedHomePosition": [wire[0].x, wire[0].y, wire[0].z], "hoverSpeed": 3,
        "cruiseSpeed": 15, "firmwareType": 3, "vehicleType": 2,
        "items": [{"type": "SimpleItem", "command": w.command, "frame": w.frame, "autoContinue": True,
                   "doJumpId": w.seq, "params": [w.param1, w.param2, w.param3, None, w.x, w.y, w.z]}
                  for w in wire[1:]]}}


def _plan_mutants(rng: random.Random) -> list[tuple[str, str]]:
    out = []
    for _ in range(MUTANTS):
        stem, mission = rng.choice(_base_missions())
        doc = copy.deepcopy(_plan_of(mission))
        choice = rng.random()
        items = doc["mission"]["items"]
        if choice < 0.15:
            doc["mission"][rng.choice(["hoverSpeed", "cruiseSpeed"])] = rng.choice(BAD_NUMBERS + BAD_POSITIVE + [None])
        elif choice < 0.3:
            do = next(i for i in items if i["command"] == 183)
            do["frame"] = rng.choice([99, 1, 8, 12, 256, HUGE])
        elif choice < 0.4:
            rng.choice(items)["command"] = rng.choice([65536, HUGE, -1])
        else:
            item = rng.choice(items)
            # params 0..2 and x, y, z (param4, the yaw, is not carried): every one is checked
            item["params"][rng.choice([0, 1, 2, 4, 5, 6])] = rng.choice(
                [v for v in BAD_NUMBERS if not (isinstance(v, float) and v != v)] + [float("inf")])
        text = json.dumps(doc).replace("Infinity", "1e400")  # JSON has no Infinity: a number beyond any double
        out.append((f"{stem}.plan", text))
    return out


def _waypoints_mutants(rng: random.Random) -> list[tuple[str, str]]:
    out = []
    for _ in range(MUTANTS):
        stem, mission = rng.choice(_base_missions())
        lines = dumps_mission(mission, "waypoints").splitlines()
        number = rng.randrange(1, len(lines))  # home (line 1, index 0) too
        fields = lines[number].split("\t")
        command = int(fields[3])
        if rng.random() < 0.2:
            column, value = rng.choice([(3, "65536"), (3, str(HUGE)), (2, "256"), (2, str(HUGE))])
        elif command == 183 and rng.random() < 0.5:
            column, value = 2, rng.choice(["99", "1", "8", "12"])
        else:
            # param1 (a hold, a DO param), x, y, z: home's x/y/z, an item's position or its params
            columns = [8, 9, 10] if number == 1 else [4, 8, 9, 10]
            column = rng.choice(columns)
            values = ["1e39", "-1e39", "1e308", "1e400", "nan", "inf", "-inf", "ten", str(HUGE)]
            if command in (178, 183) and column != 4:
                values.remove("nan")  # a DO item's unused x/y/z: NaN there is QGC's "unused" (null), not an error
            value = rng.choice(values)
        fields[column] = value
        lines[number] = "\t".join(fields)
        out.append((f"{stem}.waypoints", "\n".join(lines) + "\n"))
    return out


def _all_mutants() -> list[tuple[str, str]]:
    rng = random.Random(17)
    return _yaml_mutants(rng) + _plan_mutants(rng) + _waypoints_mutants(rng)


def test_every_mutant_is_refused_in_one_line_naming_the_file(tmp_path: Path) -> None:
    mutants = _all_mutants()
    assert len(mutants) == 3 * MUTANTS
    accepted = []
    for index, (name, text) in enumerate(mutants):
        source = str(tmp_path / f"m{index:03d}-{name}")
        try:
            loads_mission(text.encode(), source)
        except MissionError as exc:
            message = str(exc)
            assert message.startswith(source), message
            assert "\n" not in message and len(message) < 500, message
        else:
            accepted.append((source, text))
    assert not accepted, f"{len(accepted)} invalid files were accepted, e.g. {accepted[0][1][:600]}"


def test_the_cli_refuses_mutants_with_exit_1_and_sends_nothing(tmp_path: Path, capsys) -> None:
    mutants = _all_mutants()[::12]  # 30 of them through the CLI (each parses its arguments, loads, refuses)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        vehicle.setblocking(False)
        url = f"udpout:127.0.0.1:{vehicle.getsockname()[1]}"
        for index, (name, text) in enumerate(mutants):
            path = tmp_path / f"m{index:03d}-{name}"
            path.write_text(text)
            for argv in (["validate", str(path)], ["upload", str(path), "--connect", url, "--heartbeat-timeout",
                                                   "0.5"]):
                assert main(argv) == 1, (argv, text[:400])
                err = capsys.readouterr().err
                assert err.startswith(f"mission: error: {path}") and err.count("\n") == 1, err
                assert "internal error" not in err and "Traceback" not in err, err
        with pytest.raises(BlockingIOError):
            vehicle.recv(65536)  # no upload ever reached the socket


def test_the_unmutated_bases_are_valid_in_every_format(tmp_path: Path) -> None:
    """The probe's own control: without the mutation each file loads, so the refusals above are the mutation's."""
    for stem, mission in _base_missions():
        loads_mission(dumps_mission(mission, "yaml").encode(), f"{stem}.yaml")
        loads_mission(json.dumps(_plan_of(mission)).encode(), f"{stem}.plan")
        loads_mission(dumps_mission(mission, "waypoints").encode(), f"{stem}.waypoints")
