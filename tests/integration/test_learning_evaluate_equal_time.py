"""evaluate at equal time and on issue 19's scenarios: the time-deviation curves and how they are read, the new
scenarios (random gusty paths on held-out seeds, the tilt limit, model mismatch, a user's mission) deterministic
for a seed, and the CLI flags that pose a user's own mission and wind."""

import math

import numpy as np
import pytest

from mission.formats import load_mission
from mission.legs import mission_legs
from supervisor.learning import cli
from supervisor.learning.cli.evaluate import parse_wind, parse_wind_change
from supervisor.learning.evaluate import (
    EXAMPLES_DIR,
    Condition,
    UserMission,
    build_conditions,
    equal_time_readings,
    evaluate,
    goals,
    markdown_report,
    mission_runs,
    path_runs,
    pid_controller,
    reference_named,
    time_deviation_points,
)
from supervisor.learning.evaluate.equal_time import read
from supervisor.learning.evaluate.scenarios import (
    MISMATCH_MASS_SCALE,
    MISMATCH_MOTOR_LAG_SCALE,
    mismatched_airframe,
    tilt_limit_force_n,
    weight_scale,
)
from supervisor.policy import Contract

CURVE = [(1.0, 0.20), (1.2, 0.10), (1.1, 0.14)]  # (time / kinematic min, mean path deviation m), unsorted


def test_the_curve_is_read_linearly_between_its_points():
    r = read(CURVE, 1.05)
    assert r.inside and r.value == pytest.approx(0.17) and r.note == ""
    assert read(CURVE, 1.15).value == pytest.approx(0.12)
    assert read(CURVE, 1.2).value == pytest.approx(0.10) and read(CURVE, 1.2).inside  # an end is inside


def test_beyond_its_ends_the_curve_is_extended_and_said_so():
    below = read(CURVE, 0.9)  # along (1.0, 0.20)-(1.1, 0.14): slope -0.6
    assert not below.inside and below.value == pytest.approx(0.26) and below.note == "outside the curve"
    above = read(CURVE, 1.3)  # along (1.1, 0.14)-(1.2, 0.10): slope -0.4
    assert not above.inside and above.value == pytest.approx(0.06)
    assert read(CURVE, 2.0).value == 0.0  # a distance never extrapolates below zero


def test_equal_times_are_averaged_and_too_few_points_make_no_curve():
    assert read([(1.0, 0.2), (1.0, 0.4), (1.2, 0.1)], 1.0).value == pytest.approx(0.3)
    assert math.isnan(read([(1.0, 0.2)], 1.0).value)
    assert math.isnan(read([(1.0, 0.2), (float("nan"), 0.1)], 1.0).value)  # a NaN point (no run completed) dropped
    assert math.isnan(read(CURVE, float("nan")).value)


def _tiny_square_evaluation():
    square = load_mission(EXAMPLES_DIR / "square.yaml")
    path = np.array([p for _, p in square.path_ned_m()], dtype=float)
    conds = [Condition("square", "5 N from 90 deg", path_runs(path, 20.0, [(5.0, 90.0)], 1,
                                                              np.random.default_rng(1), "sq"), 5.0, 90.0)]
    base = pid_controller(Contract(), {})
    ctls = [base, pid_controller(base.contract, base.params, 2.0), reference_named("line", 20.0, {}),
            reference_named("line", 20.0, {}, lookahead_m=4.0), reference_named("carrot", 20.0, {})]
    return evaluate(ctls, conds, seed=0)


def test_a_controller_is_read_against_both_curves_at_its_own_flight_time():
    ev = _tiny_square_evaluation()
    pid_pts = time_deviation_points(ev, "square", lambda n: n.startswith("pid"))
    assert set(pid_pts) == {"pid", "pid@2"} and pid_pts["pid@2"][0] > pid_pts["pid"][0]
    (carrot,) = equal_time_readings(ev, "square")  # the two families are the curves, not judged
    assert carrot.name == "ref-carrot"
    t = carrot.summary.time_ratio
    assert carrot.pid.value == pytest.approx(read(list(pid_pts.values()), t).value)
    line_pts = time_deviation_points(ev, "square", lambda n: n.startswith("ref-line"))
    assert set(line_pts) == {"ref-line", "ref-line@4"}
    assert carrot.line.value == pytest.approx(read(list(line_pts.values()), t).value)
    assert carrot.ratio == pytest.approx(carrot.summary.path_dev_mean_m / carrot.pid.value)
    report = markdown_report(ev, "supervisor evaluate test", {})
    assert "## Headline: path deviation ÷ PID-only's at the same flight time" in report
    assert "| ref-line@4 (curve point) |" in report and "| **ref-carrot** |" in report
    assert goals(ev)[-1] == "" and "no learned policy" in "\n".join(goals(ev))  # references are not judged


def test_the_tilt_limit_wind_needs_90_percent_of_angle_max():
    force = tilt_limit_force_n(1500.0)  # sim_bridge.params' default ANGLE_MAX, 15 deg
    assert force == pytest.approx(10.66 * 9.80665 * math.tan(math.radians(13.5)), rel=1e-3)
    conds = build_conditions(["tilt"], 20.0, seed=0, tilt_starts=1)
    assert len(conds) == 8 and all(c.force_n == pytest.approx(force) for c in conds)

def test_another_airframe_is_asked_the_same_lean_as_the_t18():
    # the octa weighs 3 kg against the T-18's 10.66 kg: every scenario wind is scaled to its weight, the tilt
    # limit's by its own mass (it was the T-18's: 28 N, beyond what the octa can hold at ANGLE_MAX 30 deg)
    octa = "sim_bridge/airframes/octa_3kg.yaml"
    scale = weight_scale(octa)
    assert scale == pytest.approx(3.0 / 10.66, rel=1e-3)  # weights: the files differ in g in the 4th digit
    assert tilt_limit_force_n(3000.0, airframe=octa) == pytest.approx(3.0 * 9.80665 * math.tan(math.radians(27)),
                                                                  rel=1e-3)
    names = ["single", "square", "langley", "random", "tilt", "mismatch"]
    sizes = dict(single_n=2, square_starts=1, random_paths=4, tilt_starts=1, mismatch_starts=1)
    t18 = build_conditions(names, 20.0, seed=0, angle_max_cdeg=3000.0, **sizes)
    light = build_conditions(names, 20.0, seed=0, angle_max_cdeg=3000.0, airframe=octa, **sizes)
    assert [c.scenario for c in light] == [c.scenario for c in t18]
    for heavy, lean in zip(t18, light, strict=True):
        assert lean.force_n == pytest.approx(scale * heavy.force_n)
        for a, b in zip(heavy.runs, lean.runs, strict=True):  # the same draws, the winds scaled
            assert b.force_n == pytest.approx(scale * a.force_n) and b.gusts_rms_n == pytest.approx(
                scale * a.gusts_rms_n)
            assert np.array_equal(a.position_ned_m, b.position_ned_m)
    assert "1.41 N from 0 deg" in [c.label for c in light] and "1.41 N from 90 deg" in [c.label for c in light]
    assert build_conditions(["square"], 20.0, seed=0, square_starts=1, airframe=None)[1].label == "5 N from 0 deg"
    given = build_conditions(["single"], 20.0, seed=0, single_n=1, wind=(5.0, 90.0), airframe=octa)
    assert given[1].label == "5 N from 90 deg"  # a wind the user gives is theirs, never scaled



def test_model_mismatch_makes_the_vehicle_heavier_and_its_motors_slower():
    from sim_bridge.airframe import TAROT_T18, hover_rotor_speed_radps
    from sim_bridge.core import BatchSim

    sim = BatchSim(1, airframe=mismatched_airframe(None, MISMATCH_MASS_SCALE, MISMATCH_MOTOR_LAG_SCALE))
    assert sim.airframe["mass_kg"] == pytest.approx(1.2 * TAROT_T18["mass_kg"])
    assert sim.airframe["motor_time_constant_s"] == pytest.approx(2 * TAROT_T18["motor_time_constant_s"])
    assert sim.airframe["inertia_diag_kgm2"] == TAROT_T18["inertia_diag_kgm2"]  # a payload: nothing else changes
    assert hover_rotor_speed_radps(sim.airframe) == pytest.approx(1.2 ** 0.5 * hover_rotor_speed_radps(TAROT_T18))
    conds = build_conditions(["mismatch"], 20.0, seed=0, mismatch_starts=1)[:1]
    nominal = [Condition("square", c.label, c.runs, c.force_n, c.heading_deg) for c in conds]
    base = pid_controller(Contract(), {})
    heavy = evaluate([base], conds, seed=0).results[(0, "pid")][0]
    light = evaluate([base], nominal, seed=0).results[(0, "pid")][0]
    assert heavy.completed and light.completed and heavy.path_deviation_mean_m != light.path_deviation_mean_m


# PID-only (scaling 0.12) on the mismatch scenario, seed 0, one start per heading, with main at 25615fd (which
# rescaled BatchSim._af after construction): (mean path deviation m, time s) per heading
MISMATCH_BEFORE = [(0.12264623771381175, 21.09), (0.11802113167105302, 20.34), (0.12713676951315614, 21.19),
                   (0.14111995305524458, 22.15), (0.1321455660468313, 21.45), (0.14712473900970913, 21.6),
                   (0.14239842073521278, 21.27), (0.12288015269954289, 21.06)]


def test_the_mismatch_scenario_flies_as_it_did_when_it_rescaled_the_simulators_private_airframe():
    """The scenario's vehicle is now BatchSim's public airframe mapping, not a poke into BatchSim._af after
    construction. Not bit for bit the same: an airborne reset now spins the rotors up to the heavy vehicle's own
    hover speed (the poke left them at the T-18's, so it sagged for a moment at each reset). Every time is the
    same to the 10 ms step and the deviations agree to 2e-4 m but on one heading (1 cm)."""
    conds = build_conditions(["mismatch"], 20.0, seed=0, mismatch_starts=1)
    ev = evaluate([pid_controller(Contract(scaling_factor=0.12), {})], conds, seed=0)
    flown = [(r.path_deviation_mean_m, r.time_s) for i in range(len(conds)) for r in ev.results[(i, "pid")]]
    assert [t for _, t in flown] == pytest.approx([t for _, t in MISMATCH_BEFORE], abs=1e-9)
    diff = sorted(abs(d - d0) for (d, _), (d0, _) in zip(flown, MISMATCH_BEFORE, strict=True))
    assert diff[-2] < 2e-4 and diff[-1] < 0.015


def test_new_scenarios_are_deterministic_for_a_seed_and_random_paths_vary_with_it(tmp_path):
    mission = UserMission(EXAMPLES_DIR / "square.yaml", ((0.0, 0.0), (5.0, 90.0)), 0.5, ((3.0, 4.0, 180.0),), 1)
    kw = {"random_paths": 3, "tilt_starts": 1, "mismatch_starts": 1, "mission": mission}
    scen = ["random", "tilt", "mismatch"]
    a, b = (build_conditions(scen, 20.0, seed=4, **kw) for _ in range(2))
    base = pid_controller(Contract(), {})
    ra, rb = evaluate([base], a, seed=4), evaluate([base], b, seed=4)
    for key, runs in ra.results.items():
        for x, y in zip(runs, rb.results[key], strict=True):
            assert x.time_s == y.time_s and x.path_deviation_mean_m == y.path_deviation_mean_m
            np.testing.assert_array_equal(x.track_ned_m, y.track_ned_m)
    rand = [c for c in a if c.scenario == "random"][0].runs
    assert all(0 <= r.force_n <= 20 and 0 <= r.gusts_rms_n <= 3 and 3 <= len(r.legs) <= 7 for r in rand)
    other = [c for c in build_conditions(["random"], 20.0, seed=5, random_paths=3)][0].runs
    assert [r.force_n for r in rand] != [r.force_n for r in other]
    # a subset flies the same runs as the full set (each scenario its own stream)
    alone = build_conditions(["random"], 20.0, seed=4, random_paths=3)[0].runs
    assert [r.force_n for r in alone] == [r.force_n for r in rand]
    user = [c for c in a if c.scenario == "mission"]
    assert [c.force_n for c in user] == [0.0, 5.0] and user[1].runs[0].gusts_rms_n == 0.5
    assert user[0].runs[0].wind_changes[0].time_s == 3.0


def test_gusts_change_the_flight():
    """A RunSpec's gusts reach the simulator (the random paths and --gusts are not calm in disguise)."""
    path = np.array([p for _, p in load_mission(EXAMPLES_DIR / "square.yaml").path_ned_m()], dtype=float)
    calm = path_runs(path, 20.0, [(5.0, 0.0)], 1, np.random.default_rng(0), "g")
    gusty = [type(r)(**{**r.__dict__, "gusts_rms_n": 2.0}) for r in calm]
    base = pid_controller(Contract(), {})
    a = evaluate([base], [Condition("square", "calm", calm)], seed=0).results[(0, "pid")][0]
    b = evaluate([base], [Condition("square", "gusty", gusty)], seed=0).results[(0, "pid")][0]
    assert a.path_deviation_mean_m != b.path_deviation_mean_m


MISSION_YAML = """version: 1
name: long-legs
settings: {bounding_box_m: 20.0, default_alt_m: 12.0, speed_mps: 3.0, acceptance_radius_m: 0.635}
items:
  - {type: takeoff, alt_m: 12}
  - {type: waypoint, north_m: 30, east_m: 0}
  - {type: waypoint, north_m: 30, east_m: 25, speed_mps: 2.0}
  - {type: waypoint, north_m: 0, east_m: 0}
"""


def test_the_mission_flag_flies_the_legs_the_daemon_would_plan(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(MISSION_YAML)
    runs = mission_runs(path, 20.0, 5.0, 90.0, 3, np.random.default_rng(0))
    mission = load_mission(path)
    for run in runs:
        planned = mission_legs(mission, box_m=20.0, start_ned_m=run.position_ned_m)  # as supervisor.executor does
        assert len(run.legs) == len(planned) > 4  # the 30 m legs are split by the box
        for flown, leg in zip(run.legs, planned, strict=True):
            np.testing.assert_array_equal(flown.start_ned_m, leg.start_ned_m)
            np.testing.assert_array_equal(flown.target_ned_m, leg.target_ned_m)
            assert flown.is_item_end == leg.is_item_end
        assert run.force_n == 5.0 and run.from_heading_rad == pytest.approx(math.pi / 2)


def test_evaluate_command_judges_a_users_mission_in_their_winds(tmp_path, capsys):
    path = tmp_path / "m.yaml"
    path.write_text(MISSION_YAML)
    out = tmp_path / "r.md"
    rc = cli.main(["evaluate", "--mission", str(path), "--wind", "0@0", "--wind", "4@270", "--gusts", "0.5",
                   "--wind-change", "10:6@180", "--mission-starts", "1", "--slow-baseline", "2.5",
                   "--no-figures", "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    text = out.read_text()
    assert "## Your mission" in text and "## Square path" not in text  # a mission alone: only it
    assert "| 4 N from 270 deg, gusts 0.5 N rms, then 6 N from 180 deg at t = 10 s | pid |" in text
    assert "| 0 N from 0 deg, gusts 0.5 N rms, then 6 N from 180 deg at t = 10 s | pid@2.5 |" in text
    assert "| **all conditions** | pid@2.5 |" in text and "| pid@2.5 (curve point) |" in text


@pytest.mark.parametrize("text, expected", [("5@90", (5.0, 90.0)), ("0@0", (0.0, 0.0)), ("2.5@-90", (2.5, 270.0)),
                                            ("12@450", (12.0, 90.0))])
def test_wind_flag_parses(text, expected):
    assert parse_wind(text) == expected


def test_wind_change_flag_parses():
    assert parse_wind_change("12.5:5@90") == (12.5, 5.0, 90.0)


@pytest.mark.parametrize("argv, message", [
    (["--wind", "5"], "--wind '5': expected F@DEG"),
    (["--wind=-1@90"], "--wind '-1@90': expected F@DEG"),
    (["--wind", "nan@90"], "--wind 'nan@90': expected F@DEG"),
    (["--wind", "5@x"], "--wind '5@x': expected F@DEG"),
    (["--mission", "{m}", "--gusts", "-1"], "--gusts '-1': expected an rms gust force >= 0 N"),
    (["--mission", "{m}", "--gusts", "lots"], "--gusts 'lots': expected an rms gust force"),
    (["--mission", "{m}", "--wind-change", "5@90"], "--wind-change '5@90': expected T:F@DEG"),
    (["--mission", "{m}", "--wind-change=-3:5@90"], "--wind-change '-3:5@90': expected T:F@DEG"),
    (["--mission", "{m}", "--wind-change", "3:5"], "--wind-change '3:5': the wind '5': expected F@DEG"),
    (["--gusts", "1"], "--gusts and --wind-change apply to --mission FILE"),
    (["--wind-change", "3:5@90"], "--gusts and --wind-change apply to --mission FILE"),
    (["--wind", "5@90", "--wind", "3@0"], "several --wind need --mission FILE"),
    (["--mission", "{tmp}/none.yaml"], "--mission {tmp}/none.yaml: no such file"),
    (["--mission", "{bad}"], "--mission {bad}: "),
    (["--mission", "{m}", "--mission-starts", "0"], "--mission-starts 0: expected >= 1"),
    (["--scenario", "mission"], "--scenario mission needs --mission FILE"),
    (["--random-paths", "0"], "--random-paths 0: expected >= 1"),
    (["--tilt-starts", "0"], "--tilt-starts 0: expected >= 1"),
    (["--mismatch-starts", "-1"], "--mismatch-starts -1: expected >= 1"),
    (["--line-lookahead", "0"], "--line-lookahead 0.0: expected a lookahead > 0 m"),
])
def test_bad_evaluate_flags_are_refused_in_one_line_with_exit_2(tmp_path, capsys, argv, message):
    good, bad = tmp_path / "m.yaml", tmp_path / "bad.yaml"
    good.write_text(MISSION_YAML)
    bad.write_text("version: 1\nitems: [{type: warp, north_m: 1}]\n")
    out = tmp_path / "out" / "r.md"

    def fill(text):
        return text.replace("{tmp}", str(tmp_path)).replace("{m}", str(good)).replace("{bad}", str(bad))

    assert cli.main(["evaluate", *[fill(a) for a in argv], "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("supervisor evaluate: ") and fill(message) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.parent.exists()  # refused before any flight or file


def test_whole_sweeps_are_listed_in_the_pooled_rows_not_condition_by_condition():
    path = np.array([p for _, p in load_mission(EXAMPLES_DIR / "square.yaml").path_ned_m()], dtype=float)
    rng = np.random.default_rng(2)
    conds = [Condition("square", f"5 N from {h} deg", path_runs(path, 20.0, [(5.0, h)], 1, rng, "sq"), 5.0, h)
             for h in (0, 90)]
    base = pid_controller(Contract(), {})
    ctls = [base, pid_controller(base.contract, base.params, 2.5), pid_controller(base.contract, base.params, 2.0),
            reference_named("line", 20.0, {}), reference_named("line", 20.0, {}, lookahead_m=3.0),
            reference_named("line", 20.0, {}, lookahead_m=4.0)]
    report = markdown_report(evaluate(ctls, conds, seed=0), "test", {})
    assert "| 5 N from 90 deg | pid |" in report and "| 5 N from 90 deg | ref-line |" in report
    assert "| 5 N from 90 deg | pid@2 |" not in report and "| **all 8 headings** | pid@2 |" in report
    assert "| pid@2 (curve point) |" in report


def test_without_a_speed_sweep_the_goals_say_what_is_missing_not_nan():
    """An evaluation of a policy beside PID-only alone (no --slow-baseline) has no curve to read at equal time:
    the goals said "nanx PID-only's nan m ... not met"; they now say which flags would give the curves."""
    from supervisor.learning.evaluate import controller_from_policy

    square = load_mission(EXAMPLES_DIR / "square.yaml")
    path = np.array([p for _, p in square.path_ned_m()], dtype=float)
    conds = [Condition("square", "5 N from 90 deg", path_runs(path, 20.0, [(5.0, 90.0)], 1,
                                                              np.random.default_rng(1), "sq"), 5.0, 90.0)]
    policy = controller_from_policy(EXAMPLES_DIR.parents[1] / "supervisor" / "policies" / "td3.npz")
    ev = evaluate([pid_controller(policy.contract, policy.params), policy], conds, seed=0)
    text = "\n".join(goals(ev))
    assert "nan" not in text, text
    assert "not judged at equal time: PID-only's speed sweep has fewer than two points (add --slow-baseline" in text
    assert "below ref-line's curve: not judged (add --reference line and --line-lookahead M" in text
    assert "nan" not in "\n".join(markdown_report(ev, "test", {}).splitlines()[:40])
