"""Flight log round trip, a torn last line, the summary and the plot."""

from __future__ import annotations

import numpy as np
import pytest

from supervisor.flightlog import FlightLog, read_log
from supervisor.plot import plot_flight, summarize, time_series


def _write_flight(directory):
    log = FlightLog(directory, name="f")
    legs = [{"index": 0, "start_ned_m": [0, 0, -10], "target_ned_m": [10, 0, -10], "item_seq": 1,
             "is_item_end": True, "corridor_half_width_m": 10, "acceptance_radius_m": 0.6},
            {"index": 1, "start_ned_m": [10, 0, -10], "target_ned_m": [10, 10, -10], "item_seq": 2,
             "is_item_end": True, "corridor_half_width_m": 10, "acceptance_radius_m": 0.6}]
    log.write("start", 0.0, legs=legs, policy=True)
    for i in range(21):
        leg = 0 if i <= 10 else 1
        pos = np.array([i, 0.3, -10.0]) if leg == 0 else np.array([10.0, i - 10, -10.0])
        log.write("telemetry", i * 0.5, leg=leg, position_ned_m=pos, velocity_ned_mps=np.zeros(3))
        log.write("setpoint", i * 0.5, leg=leg, offset_ned_m=np.array([0.1, -0.2, np.nan]),
                  setpoint_ned_m=pos + 1, observation=None, action=None)
        if i in (10, 20):
            log.write("event", i * 0.5, event="leg_reached", leg=leg)
    log.write("end", 10.0, outcome="completed", error="")
    log.close()
    return log.path


def test_roundtrip_and_summary(tmp_path):
    path = _write_flight(tmp_path)
    records = read_log(path)
    assert records[0]["kind"] == "start" and records[-1]["kind"] == "end"
    assert records[2]["offset_ned_m"][2] is None  # NaN is written as null, the file stays JSON
    s = summarize(records)
    assert s["waypoints_reached"] == 2 and s["waypoints"] == 2 and s["outcome"] == "completed"
    # the paper's leg-line XTE: 0.3 m off leg 0's line; the path deviation counts from the first waypoint, leg 0's
    # target, reached at the 11th sample (logged before its event here), and leg 1 is flown on its line
    assert s["leg_line_xte_max_m"] == pytest.approx(0.3)
    assert s["path_deviation_max_m"] == pytest.approx(0.0, abs=1e-6) and s["path_deviation_samples"] == 10
    # ten approach samples 0.3 m off, and (10, 0.3), on leg 1 itself
    assert s["approach_deviation_mean_m"] == pytest.approx(3.0 / 11, abs=1e-6)
    assert s["flight_time_s"] == pytest.approx(10.0)


def test_torn_last_line_is_skipped_but_a_torn_middle_is_an_error(tmp_path):
    path = _write_flight(tmp_path)
    text = path.read_text()
    path.write_text(text + '{"t": 1, "kind": "tel')
    assert read_log(path)[-1]["kind"] == "end"
    lines = text.splitlines()
    lines[3] = lines[3][:10]
    path.write_text("\n".join(lines))
    with pytest.raises(ValueError, match="line 4 is not JSON"):
        read_log(path)


@pytest.mark.parametrize("line", ['{"t": 1.0, "boot_s": 2.0}', "[1, 2]", '"text"', '{"kind": 3}'])
def test_a_line_that_is_no_record_is_named(tmp_path, line):
    """JSON that is not a record (another program's JSONL) ended in a KeyError traceback in `supervisor plot`."""
    path = _write_flight(tmp_path)
    lines = path.read_text().splitlines()
    lines.insert(2, line)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"line 3 is not a flight log record \(a JSON object with a 'kind'\)"):
        read_log(path)


def test_plot_writes_a_png(tmp_path):
    path = _write_flight(tmp_path)
    out = tmp_path / "flight.png"
    summary = plot_flight(path, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert summary["waypoints_reached"] == 2


def test_both_time_panels_share_one_zero(tmp_path):
    """The cross-track panel counted from the first telemetry, the offsets panel from the first setpoint:
    the same label, zeros about 6 s apart in a real flight (the take-off streams telemetry, no setpoints)."""
    records = read_log(_write_flight(tmp_path))
    first_setpoint = next(i for i, r in enumerate(records) if r["kind"] == "setpoint")
    del records[first_setpoint]  # the flight's setpoints now start 0.5 s after its telemetry
    series = time_series(records)
    assert series["deviation_t_s"][0] == 0.0
    assert series["offsets_t_s"][0] == pytest.approx(0.5)
    assert series["offsets_ned_m"].shape == (20, 3)


def test_plot_refuses_a_log_without_legs(tmp_path):
    log = FlightLog(tmp_path, name="empty")
    log.write("event", None, event="state")
    log.close()
    with pytest.raises(ValueError, match="no 'start' record"):
        plot_flight(log.path, tmp_path / "x.png")


def test_names_never_collide(tmp_path):
    a, b = FlightLog(tmp_path, name="same"), FlightLog(tmp_path, name="same")
    assert a.path != b.path
    a.close()
    b.close()


def test_prune_keeps_the_newest_logs_in_flight_order(tmp_path):
    from supervisor.flightlog import prune

    names = ["flight-20261216T205959Z.jsonl", "flight-20261216T210000Z.jsonl", "flight-20261216T210000Z-2.jsonl",
             "flight-20261216T210001Z.jsonl", "notes.txt"]
    for name in names:
        (tmp_path / name).write_text("{}\n")
    removed = prune(tmp_path, 2)
    assert [p.name for p in removed] == names[:2]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[2:])  # not its own files only: not notes
    assert prune(tmp_path, 5) == []


def test_a_failing_write_ends_the_log_not_the_caller(tmp_path, caplog):
    import errno

    log = FlightLog(tmp_path, name="full")
    log.write("start", 0.0, legs=[])

    def disk_full(_text):
        raise OSError(errno.ENOSPC, "No space left on device")

    log._fh.write = disk_full
    log.write("telemetry", 1.0)  # must not raise: a full SD card must never stop the flight
    log.write("telemetry", 2.0)
    assert "No space left" in log.failed
    assert sum("writing failed" in r.message for r in caplog.records) == 1
    log.close()
    assert [r["kind"] for r in read_log(tmp_path / "full.jsonl")] == ["start"]


def test_plot_command_prints_the_judged_flight(tmp_path, capsys):
    from supervisor.cli import main

    path = _write_flight(tmp_path)
    assert main(["plot", str(path), "-o", str(tmp_path / "f.png")]) == 0
    lines = capsys.readouterr().out.splitlines()
    # aligned `name: value unit` lines with centimetres, not one long sentence (nor a dict)
    assert lines[0] == f"wrote {tmp_path / 'f.png'}"
    words = [" ".join(line.split()) for line in lines]
    assert {"outcome: completed", "waypoints reached: 2/2", "path deviation mean: 0.00 m",
            "flight time: 10.0 s"} <= set(words), lines
    # 11 samples 0.3 m off leg 0 and 10 on leg 1: 3.3 / 21 m
    assert {"approach deviation mean: 0.27 m", "leg line xte mean: 0.16 m"} <= set(words), lines
    widths = {line.index(":") + len(line[line.index(":") + 1:]) - len(line[line.index(":") + 1:].lstrip())
              for line in lines[1:]}
    assert len(widths) == 1, lines  # the values start in one column


def test_the_plot_title_names_policy_wind_mission_and_the_summarys_flight_time(tmp_path):
    from supervisor.plot import plot_title

    records = read_log(_write_flight(tmp_path))
    start, summary = records[0], summarize(records)
    untold = plot_title({**start, "policy": {"path": "supervisor/policies/td3.npz"}}, summary)
    assert untold == ("mission from the autopilot · policy td3.npz · wind unknown · flight time 10.0 s "
                      "(autopilot clock, take-off included)")
    told = plot_title({**start, "policy": None}, summary, mission="square", wind="5 N from 90°")
    assert told.startswith("square · policy none (PID only) · wind 5 N from 90° · flight time 10.0 s")
    # the time panels count from where the flight time starts: their axis spans the same 10 s
    assert time_series(records)["offsets_t_s"][-1] == pytest.approx(summary["flight_time_s"])
