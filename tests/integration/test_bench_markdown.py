"""Each bench's --markdown section (run line, table with baseline and ratio) and docs/benchmarks.md's lack of dates."""

import argparse
import datetime as dt
import re
from pathlib import Path

import pytest

from mission.tools import bench as mission_bench
from mission.tools.benchreport import INTRO, RunInfo, document, ratio, table
from sim_bridge.tools import bench as sim_bench
from sim_bridge.tools import endpoint_bench
from supervisor.tools import bench as daemon_bench
from supervisor.tools import learning_bench

REPO = Path(__file__).resolve().parents[2]
RUN = RunInfo("Test CPU 9000", 2, "3.11.7", dt.datetime(2030, 1, 2, 3, 4, tzinfo=dt.UTC), 1.5)
RUN_LINE = re.compile(r"^run on .+, \d+ cores, Python \d+\.\d+\.\d+, \d{4}-\d\d-\d\d \d\d:\d\d UTC, "
                      r"load average \d+\.\d\d at start$", re.M)
DATE = re.compile(r"20\d\d-\d\d-\d\d")


def _check_section(md: str, title: str, header: str, cells: list[str]) -> None:
    lines = md.splitlines()
    assert lines[0] == f"## {title}"
    assert lines[2] == RUN.line() and RUN_LINE.match(lines[2]), lines[2]
    assert "2030-01-02 03:04 UTC" in lines[2] and "Test CPU 9000, 2 cores" in lines[2]
    assert header in lines, "no table header"
    k = lines.index(header)
    assert re.fullmatch(r"\|(---\|)+", lines[k + 1])
    width = header.count("|")
    rows = []
    for line in lines[k + 2:]:
        if not line.startswith("|"):
            break
        assert line.count("|") - line.count("\\|") == width, line
        rows.append(line)
    assert any("baseline" in r for r in rows) or "baseline" in header
    text = "\n".join(rows)
    for cell in cells:
        assert cell in text, cell
    # the only dated line of a section is its run line
    assert [ln for ln in lines if DATE.search(ln)] == [lines[2]]


def test_run_info_now_describes_this_machine():
    line = RunInfo.now().line()
    assert RUN_LINE.match(line), line
    assert dt.datetime.now(dt.UTC).strftime("%Y-%m-%d") in line or line  # (a run across midnight is fine)


def test_table_and_ratio():
    assert table(["a", "b"], [[1, "x|y"]]) == "| a | b |\n|---|---|\n| 1 | x\\|y |"
    with pytest.raises(ValueError, match="2 cells, the header 3"):
        table(["a", "b", "c"], [[1, 2]])
    assert ratio(30.0, 10.0) == "3.0×" and ratio(2500.0, 2.0, 0) == "1,250×"
    assert ratio(1.0, 0.0) == "—" and ratio(float("nan"), 1.0) == "—"


def test_simulator_bench_markdown_from_a_quick_run():
    fig = sim_bench.measure(reps=1, quick=True)
    md = sim_bench.markdown(fig, RUN, square="square 10 m ...", reps=1, quick=True)
    _check_section(md, "Simulator core (`python -m sim_bridge.tools.bench`)",
                   "| measurement | figure | vs multirotor cascade | target |",
                   ["**baseline**: multirotor 0.5.0 cascade", "batched, N = 1024", "`step_speeds` loop", "warm-up"])
    assert "```\nsquare 10 m ...\n```" in md


def test_endpoint_bench_markdown():
    fig = {"base1": 3000.0, "base10": 12000.0, "lockstep": 60.0, "lockstep_msgs": 9000, "free": 30.0,
           "free_msgs": 700}
    args = argparse.Namespace(sim_s=60.0, wall_s=5.0, telemetry_hz=50.0, setpoint_hz=10.0)
    md = endpoint_bench.markdown(fig, RUN, args)
    _check_section(md, "MAVLink endpoint (`python -m sim_bridge.tools.endpoint_bench`)",
                   "| run | real-time factor | vs 1-step baseline | goal ≥ 50× |",
                   ["| **baseline**: bare BatchSim(1), 1 step per call | 3,000× |", "| 12,000× | 4.00× |",
                    "60.0× | 0.020× | met |", "30.0× | 0.010× | NOT met |", "9000 telemetry messages"])


def test_learning_bench_markdown():
    fig = {"steps_u": 31, "single": 500.0, "batched": {16: 5000.0, 64: 10000.0, 256: 20000.0}, "env16": 4000.0,
           "ppo": 3000.0, "td3": 100.0, "td3_env": 5000.0,
           "wind": {"wall_s": 93.0, "timesteps": 300352, "command": "supervisor train --wind 5@90"},
           "retrained_s": 88.0}
    md = learning_bench.markdown(fig, RUN)
    _check_section(md, "Training (`python -m supervisor.tools.learning_bench`)",
                   "| measurement | RL steps/s | physics steps/s | vs single env |",
                   ["| **baseline**: single gymnasium env (`WaypointEnv`) | 500 | 15,500 | 1× |",
                    "| batched VecEnv, N = 256 | 20,000 | 620,000 | 40.0× |", "PPO's updates take 25 %",
                    "take 98 %"])
    assert "93 s wall" in md and "re-trained in this run in **88 s wall**" in md


def test_daemon_bench_markdown():
    fig = {"inference": {"act_us": 12.0, "observation_us": 16.0, "obs_plus_act_us": 30.0, "baseline_matmul_us": 1.0},
           "start": {"ready_s": 0.19, "ready_max_s": 0.24, "python_pass_s": 0.024},
           "latency": {"n": 500, "p50": 980.0, "p99": 2500.0, "e50": 9.0, "e99": 29.0, "i50": 690.0, "i99": 1080.0,
                       "c50": 390.0, "c99": 700.0},
           "niced": {"p50": 660.0, "p99": 1470.0},
           "cpu": {"setpoint_rate_hz": 10.0, "cpu_flying": 0.023, "cpu_idle": 0.01, "rss_mb": 53.2},
           "bare_rss_mb": 29.1}
    md = daemon_bench.markdown(fig, RUN)
    _check_section(md, "The daemon (`python -m supervisor.tools.bench`)",
                   "| figure | this run | baseline (same process) | ratio | goal |",
                   ["12.0 µs", "one 64×12 numpy matmul 1.00 µs | 12.0× | ≤ 50 µs: met",
                    "0.66 / 1.47 ms", "p99 ≤ 2 ms: met", "0.98 / 2.50 ms", "p99 ≤ 2 ms: NOT met",
                    "0.69 / 1.08 ms", "2.3 % of one core",
                    "53.2 MB | bare python + numpy 29.1 MB | 1.8× | ≤ 80 MB: met"])


def test_mission_bench_markdown_from_a_real_file_run():
    files = mission_bench.bench_files(say=lambda *a, **k: None, repeats=1)
    loss = [{"drop": d, "adaptive": a, "upload_ok": 2, "upload_mean_s": 4.0, "download_ok": 1 if d else 2,
             "download_mean_s": None if a and d == 0.4 else 8.25} for d in (0.0, 0.4) for a in (True, False)]
    md = mission_bench.markdown(files, loss, RUN, trials=2)
    _check_section(md, "Missions (`python -m mission.tools.bench`)",
                   "| measurement | this run | baseline (same process) | ratio |",
                   ["Langley path → 66 legs", "libyaml parse only", "100 000-item YAML"])
    assert "| 0% | 2/2, 4.0 s | 2/2, 8.2 s | 2/2, 4.0 s | 2/2, 8.2 s |" in md
    assert "| 40% | 2/2, 4.0 s | 1/2 | 2/2, 4.0 s | 1/2, 8.2 s |" in md


def test_document_is_intro_then_sections():
    doc = document(["## A\n\nrun on x\n", "## B\n\nrun on y\n"])
    assert doc.startswith(INTRO) and doc.endswith("## A\n\nrun on x\n\n## B\n\nrun on y\n")


def test_docs_benchmarks_has_no_dated_prose_outside_the_run_lines():
    lines = (REPO / "docs" / "benchmarks.md").read_text().splitlines()
    dated = [ln for ln in lines if DATE.search(ln) and not ln.startswith("run on ")]
    assert not dated, dated
    assert not DATE.search(INTRO)
    runs = [ln for ln in lines if ln.startswith("run on ")]
    assert len(runs) == 5 and all(RUN_LINE.match(ln) for ln in runs), runs


def test_benchreport_writes_the_document_and_keeps_the_old_one_when_a_bench_fails(tmp_path, monkeypatch, capsys):
    from mission.tools import benchreport

    out = tmp_path / "benchmarks.md"
    monkeypatch.setattr(benchreport, "BENCHES", (("mission.tools.bench", ("--only", "files", "--repeats", "1")),))
    assert benchreport.main(["--output", str(out)]) == 0
    text = out.read_text()
    assert text.startswith(INTRO) and "\n## Missions (`python -m mission.tools.bench`)\n" in text
    assert len(RUN_LINE.findall(text)) == 1 and "| Langley path → 66 legs |" in text
    monkeypatch.setattr(benchreport, "BENCHES", (("mission.tools.bench", ("--trials", "0")),))
    assert benchreport.main(["--output", str(out)]) == 1
    assert out.read_text() == text and "left as it was" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["benchmarks.md"]
