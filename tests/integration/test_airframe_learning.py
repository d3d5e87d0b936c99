"""Training and evaluating for another airframe: `--airframe FILE --params-file FILE.parm` reach the simulator
the learner flies, and the airframe goes into the model and the exported policy's metadata."""

from __future__ import annotations

import math

import pytest

from sim_bridge.airframe import AIRFRAMES_DIR, OCTA_3KG_PATH
from supervisor.learning import cli
from supervisor.learning.batch import EpisodeConfig, LegBatch
from supervisor.learning.evolve import EvolveSettings
from supervisor.policy import NumpyPolicy

OCTA_PARM = AIRFRAMES_DIR / "octa_3kg.parm"


def test_episode_config_airframe_builds_that_vehicle() -> None:
    assert LegBatch(2, EpisodeConfig()).sim.airframe["mass_kg"] == 10.66
    octa = LegBatch(2, EpisodeConfig(airframe=str(OCTA_3KG_PATH))).sim
    assert octa.airframe["mass_kg"] == 3.0 and octa.airframe["arm_length_m"] == 0.35
    assert LegBatch(1, EvolveSettings(airframe=str(OCTA_3KG_PATH)).episode_config()).sim.airframe["mass_kg"] == 3.0


def test_tip_limit_follows_angle_max() -> None:
    """Copter's ANGLE_MAX 30 deg: a 25 deg lean is allowed, not a tip-over (the paper's limit is 1.5 x 15 deg)."""
    import math

    assert LegBatch(1, EpisodeConfig()).config.reward.tip_limit_rad == 1.5 * math.pi / 12
    wide = LegBatch(1, EpisodeConfig(params={"ANGLE_MAX": 3000.0})).config.reward.tip_limit_rad
    assert wide == pytest.approx(math.radians(45.0))


def test_evolve_for_the_octa_records_airframe_and_gains_in_the_policy(tmp_path) -> None:
    npz = tmp_path / "octa.npz"
    rc = cli.main(["evolve", "--iterations", "1", "--population", "2", "--paths", "1", "--seed", "1",
                   "--airframe", str(OCTA_3KG_PATH), "--params-file", str(OCTA_PARM),
                   "-o", str(tmp_path / "octa.zip"), "--export", str(npz), "--no-progress"])
    assert rc == 0
    meta = NumpyPolicy.load(npz).metadata
    airframe = meta.extra["airframe"]
    assert airframe["file"] == str(OCTA_3KG_PATH) and airframe["mass_kg"] == 3.0
    assert airframe["name"].startswith("Generic 3 kg octocopter")
    assert meta.gains["ANGLE_MAX"] == 3000.0 and meta.gains["PSC_VELXY_P"] == 2.0
    assert meta.extra["settings"]["airframe"] == str(OCTA_3KG_PATH)


def test_default_training_records_the_t18(tmp_path) -> None:
    rc = cli.main(["evolve", "--iterations", "1", "--population", "2", "--paths", "1", "-o", str(tmp_path / "t.zip"),
                   "--export", str(tmp_path / "t.npz"), "--no-progress"])
    assert rc == 0
    airframe = NumpyPolicy.load(tmp_path / "t.npz").metadata.extra["airframe"]
    assert airframe["file"] is None and airframe["name"] == "Tarot T-18 octorotor (flat X8)"


def test_bad_airframe_is_refused_before_training(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(OCTA_3KG_PATH.read_text().replace("arm_length_m: 0.35", "arm_length_m: 0"))
    for argv in (["evolve", "--iterations", "1", "--population", "2", "--paths", "1", "-o", str(tmp_path / "x.zip")],
                 ["evaluate", "--scenario", "square", "--square-starts", "1", "-o", str(tmp_path / "r.md"),
                  "--no-figures"]):
        assert cli.main([*argv, "--airframe", str(bad), "--no-progress"] if argv[0] == "evolve"
                        else [*argv, "--airframe", str(bad)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "bad.yaml" in err[0] and "'arm_length_m'" in err[0], err
        assert not (tmp_path / "x.zip").exists()


def test_evaluate_flies_the_airframe_asked_for(tmp_path) -> None:
    from sim_bridge.params import read_parm
    from supervisor.learning import evaluate as ev
    from supervisor.policy import Contract

    conds = ev.build_conditions(["square"], 20.0, 0, square_starts=1)[:1]  # calm air, one start
    pid = ev.pid_controller(Contract(), read_parm(OCTA_PARM))
    t18 = ev.evaluate([pid], conds).results[(0, pid.name)][0]
    octa = ev.evaluate([pid], conds, airframe=str(OCTA_3KG_PATH)).results[(0, pid.name)][0]
    again = ev.evaluate([pid], conds, airframe=str(OCTA_3KG_PATH)).results[(0, pid.name)][0]
    assert octa.completed and t18.completed
    assert (octa.track_ned_m == again.track_ned_m).all()
    assert octa.track_ned_m.shape != t18.track_ned_m.shape or not (octa.track_ned_m == t18.track_ned_m).all()
    # and from the command line
    out = tmp_path / "r.md"
    assert cli.main(["evaluate", "--scenario", "square", "--square-starts", "1", "-o", str(out), "--no-figures",
                     "--airframe", str(OCTA_3KG_PATH), "--params-file", str(OCTA_PARM)]) == 0
    assert "square" in out.read_text()


def test_octa_flies_the_square_pid_only_with_copter_defaults() -> None:
    """The square from 8 wind headings in 1.465 N: the drag of SITL's octa model at 1.6 m/s (0.745 * 1.6 +
    0.1068 * 1.6^2), the same push per kg as 5 N on the T-18. Every run completes; the figures are printed to
    compare with ArduPilot SITL's own AUTO flights of this airframe (DESIGN.md section 5)."""
    import numpy as np

    from sim_bridge.params import default_params, read_parm
    from supervisor.learning.evaluate.runner import CAPTURE_TRANSIENT_M
    from supervisor.learning.evaluate.scenarios import EXAMPLES_DIR, mission_path_ned_m, path_runs
    from supervisor.learning.fly import fly, pid_only
    from supervisor.policy import Contract

    params = read_parm(OCTA_PARM)
    limits = {**default_params(), **params}
    square = mission_path_ned_m(EXAMPLES_DIR / "square.yaml")
    runs = path_runs(square, 20.0, [(1.465, h) for h in range(0, 360, 45)], 1, np.random.default_rng(0), "sq")
    results = fly(runs, pid_only, EpisodeConfig(contract=Contract(), params=params, airframe=str(OCTA_3KG_PATH)),
                  seed=0, v_max_mps=limits["WPNAV_SPEED"] / 100, a_max_mpss=limits["WPNAV_ACCEL"] / 100,
                  capture_transient_m=CAPTURE_TRANSIENT_M)
    metrics = [r.metrics for r in results]
    assert all(m.completed for m in metrics), [m.outcome for m in metrics]
    mean_m = float(np.mean([m.path_deviation.mean_m for m in metrics]))
    max_m = float(np.max([m.path_deviation.max_m for m in metrics]))
    time_ratio = float(np.mean([m.path_time_s / m.path_kinematic_min_s for m in metrics]))
    print(f"\nocta PID-only, square, 1.465 N x 8 headings: path deviation mean {mean_m:.3f} m, max {max_m:.3f} m, "
          f"time {time_ratio:.3f} x kinematic minimum")
    assert mean_m < 0.4 and max_m < 1.0 and time_ratio < 1.2


def test_the_shipped_octa_policy_is_the_octas_and_keeps_closer_to_the_path_than_pid_only() -> None:
    """td3_v2_octa (contract v2, cloned on the octa with Copter's default gains from the T-18's td3, whose
    horizontal flight is faster there than the octa's own td3_octa: the results notes) carries its airframe and
    gains, and on the octa's square in its weight-scaled wind keeps to the path better than PID-only (the results
    page: docs/results_octa.md)."""
    import numpy as np

    from sim_bridge.params import read_parm
    from supervisor.learning import evaluate as ev

    policy = NumpyPolicy.load("supervisor/policies/td3_v2_octa.npz")
    settings = policy.metadata.extra["settings"]
    assert policy.contract.version == 2 and settings["airframe"] == "sim_bridge/airframes/octa_3kg.yaml"
    assert policy.metadata.command.startswith("supervisor clone --teacher supervisor/policies/td3.npz --airframe "
                                              "sim_bridge/airframes/octa_3kg.yaml --params-file "
                                              "sim_bridge/airframes/octa_3kg.parm")
    assert settings["params"] == read_parm(OCTA_PARM)
    lean = policy.contract.observation_names.index("roll_rad")  # its lean scaled by the octa's 30 deg ANGLE_MAX
    assert policy.contract.obs_high[lean] == pytest.approx(math.radians(read_parm(OCTA_PARM)["ANGLE_MAX"] / 100))
    v1 = NumpyPolicy.load("supervisor/policies/td3_octa.npz").metadata.extra["settings"]  # the octa's v1, shipped
    assert v1["airframe"] == settings["airframe"] and v1["params"] == settings["params"]
    octa = ev.controller_from_policy("supervisor/policies/td3_v2_octa.npz")
    conds = ev.build_conditions(["square"], 20.0, 0, square_starts=1, airframe=str(OCTA_3KG_PATH))[1:3]
    flown = ev.evaluate([ev.pid_controller(octa.contract, octa.params), octa], conds, airframe=str(OCTA_3KG_PATH))
    pid, learned = ([r for i in range(2) for r in flown.results[(i, name)]] for name in ("pid", octa.name))
    assert all(r.completed for r in pid + learned)
    assert np.mean([r.path_deviation_mean_m for r in learned]) < 0.6 * np.mean([r.path_deviation_mean_m for r in pid])
