"""evaluate's yardsticks beside PID-only: the slowed PID-only baseline (what flying slower alone buys) and the
split of the mean cross-track error into capture transients and the rest of the flight."""

import numpy as np
import pytest

from supervisor.learning import cli
from supervisor.learning.batch import EpisodeConfig
from supervisor.learning.evaluate import (
    EXAMPLES_DIR,
    Condition,
    build_conditions,
    evaluate,
    headline,
    markdown_report,
    mission_path_ned_m,
    path_runs,
    pid_controller,
    tradeoff,
    write_figures,
)
from supervisor.learning.fly import fly, pid_only
from supervisor.learning.reward import RewardConfig
from supervisor.policy import Contract


def _square_runs(n: int = 2, seed: int = 3):
    square = mission_path_ned_m(EXAMPLES_DIR / "square.yaml")
    return path_runs(square, 20.0, [(5.0, 90.0)], n, np.random.default_rng(seed), "sq")


def test_capture_transient_is_a_part_of_the_mean_error_after_each_waypoint():
    cfg = EpisodeConfig(contract=Contract(), reward=RewardConfig(bounding_box_m=20.0))
    runs = _square_runs()
    by_length = {m: fly(runs, pid_only, cfg, seed=0, capture_transient_m=m) for m in (0.0, 1.0, 3.0, 1e9)}
    for r0, r1, r3, rall in zip(*by_length.values(), strict=True):
        # the flight itself does not depend on how it is accounted
        assert r0.mean_xte_m == r1.mean_xte_m == r3.mean_xte_m == rall.mean_xte_m
        # the transient lasts until the vehicle first gets that far along the new leg (0 m: while it is
        # still behind the waypoint it captured)
        assert 0.0 <= r0.capture_xte_m < r1.capture_xte_m < r3.capture_xte_m < rall.capture_xte_m < r1.mean_xte_m
        assert 0.0 <= r0.capture_time_fraction < r1.capture_time_fraction < r3.capture_time_fraction
        assert r3.capture_time_fraction < rall.capture_time_fraction < 1.0
        # (rall < 1: the first leg, from the random start, never counts: it does not begin at a waypoint)
    # a single leg has no waypoint before it
    single = build_conditions(["single"], 20.0, seed=0, single_n=3)[1].runs
    assert all(r.capture_xte_m == 0.0 for r in fly(single, pid_only, cfg, seed=0))


def test_slowed_baseline_flies_slower_against_the_same_kinematic_minimum():
    conds = [Condition("square", "5 N from 90 deg", _square_runs(), 5.0, 90.0)]
    base = pid_controller(Contract(), {})
    slow = pid_controller(base.contract, base.params, 2.0)
    assert slow.name == "pid@2" and slow.params["WPNAV_SPEED"] == 200.0 and "WPNAV_SPEED" not in base.params
    ev = evaluate([base, slow], conds, seed=0)
    fast_runs, slow_runs = ev.results[(0, "pid")], ev.results[(0, "pid@2")]
    for f, s in zip(fast_runs, slow_runs, strict=True):
        assert s.kinematic_min_s == f.kinematic_min_s  # one yardstick: the first controller's limits
        assert s.completed and s.time_s > 1.15 * f.time_s
    assert np.mean([r.mean_xte_m for r in slow_runs]) < np.mean([r.mean_xte_m for r in fast_runs])
    verdict = "\n".join(headline(ev))
    assert "`pid@2`**" in verdict and "Slowed PID-only baseline" in verdict and "Goal" not in verdict
    report = markdown_report(ev, "test", {})
    assert "Where the error is" in report and "| pid@2 |" in report


@pytest.mark.parametrize("speed", [0.0, -1.0, float("nan"), 0.05, 100.0])
def test_slowed_baseline_refuses_impossible_speeds(speed):
    with pytest.raises(ValueError, match="speed|WPNAV_SPEED"):
        pid_controller(Contract(), {}, speed)


def test_evaluate_command_adds_slowed_baselines(tmp_path, capsys):
    out = tmp_path / "r.md"
    rc = cli.main(["evaluate", "--slow-baseline", "2.5", "--reference", "carrot", "--scenario", "single",
                   "--single-legs", "2", "--no-figures", "-o", str(out)])
    assert rc == 0
    text = out.read_text()
    assert "| no wind | pid@2.5 |" in text and "`pid@V` is PID-only flown with WPNAV_SPEED lowered" in text
    assert cli.main(["evaluate", "--slow-baseline", "0.01", "--scenario", "single", "-o", str(out)]) == 1
    assert "WPNAV_SPEED" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="needs --baseline pid"):
        cli.main(["evaluate", "--baseline", "none", "--slow-baseline", "2", "--reference", "carrot",
                  "--scenario", "single", "-o", str(out)])


def test_tradeoff_places_pid_at_one_and_the_slowed_baseline_slower_and_lower(tmp_path):
    conds = [Condition("square", "5 N from 90 deg", _square_runs(), 5.0, 90.0),
             Condition("square", "no wind", _square_runs(), 0.0, 0.0)]
    base = pid_controller(Contract(), {})
    ev = evaluate([base, pid_controller(base.contract, base.params, 2.0)], conds, seed=0)
    pts = tradeoff(ev, "square")
    assert set(pts) == {"pid", "pid@2"} and pts["pid"][1] == 1.0
    assert pts["pid@2"][0] > pts["pid"][0] and pts["pid@2"][1] < 1.0
    assert tradeoff(ev, "rotated") == {}  # a scenario not flown has no points (and no panel)
    figs = write_figures(ev, tmp_path)
    assert any(rel.endswith("tradeoff.png") for rel in figs.values())
    assert (tmp_path / "tradeoff.png").stat().st_size > 0


@pytest.mark.parametrize("argv, message", [
    (["train", "-o", "/proc/nope/x.zip"], "-o /proc/nope/x.zip: cannot write there"),
    (["train", "-o", "{tmp}/m.zip", "--export", "{tmp}/m.txt"], "--export {tmp}/m.txt: expected a .npz file"),
    (["train", "-o", "{tmp}/m.zip", "--batch-size", "1"], "batch_size=1 (expected >= 2)"),
    (["train", "-o", "{tmp}/m.zip", "--ent-coef", "nan"], "ent_coef=nan"),
    (["train", "-o", "{tmp}/m.zip", "--log-std-init", "100"], "log_std_init=100.0 (expected -20..5"),
    (["evolve", "-o", "{tmp}/e.zip", "--xte-weight", "nan"], "xte_weight=nan"),
    (["evolve", "-o", "{tmp}/e.zip", "--time-weight", "-1"], "time_weight=-1.0"),
    (["evaluate", "--scenario", "single", "--notes", "{tmp}/missing.md", "-o", "{tmp}/r.md"],
     "--notes {tmp}/missing.md: No such file or directory"),
    (["evolve", "-o", "{tmp}/e.zip", "--params-file", "{tmp}/missing.parm"],
     "--params-file {tmp}/missing.parm: No such file or directory"),
    (["evaluate", "--scenario", "single", "-o", "/proc/nope/r.md"], "-o /proc/nope/r.md: cannot write there"),
    (["train", "-o", "{tmp}/m.zip", "--seed", "-1"], "seed=-1 (expected >= 0)"),
    (["train", "-o", "{tmp}/m.zip", "--checkpoint-every", "-5"], "--checkpoint-every -5: expected >= 0"),
    (["train", "-o", "{tmp}/m.zip", "--tensorboard", "/proc/nope/tb"], "--tensorboard /proc/nope/tb: cannot write"),
    (["evolve", "-o", "{tmp}/e.zip", "--seed", "-2"], "seed=-2 (expected >= 0)"),
    (["td3", "-o", "{tmp}/t.zip", "--seed", "-1"], "seed=-1 (expected >= 0)"),
    (["td3", "-o", "{tmp}/t.zip", "--critic-width", "256,abc"], "--critic-width '256,abc': expected comma-separated"),
    (["export", "{tmp}/m.zip", "-o", "/proc/nope/m.npz"], "-o /proc/nope/m.npz: cannot write there"),
    (["export", "{tmp}/m.zip", "-o", "{tmp}/m.txt"], "-o {tmp}/m.txt: expected a .npz file"),
    (["export", "{tmp}/m.zip", "-o", "{file}/m.npz"], "cannot write there (a part of the path is a file, not a"),
    (["tune", "--trials", "1", "--storage", "sqlite:///{tmp}/t.db", "--out-dir", "/proc/nope"],
     "--out-dir /proc/nope: cannot write there"),
    (["evaluate", "--scenario", "single", "--square-starts", "0", "-o", "{tmp}/r.md"],
     "--square-starts 0: expected >= 1"),
    (["evaluate", "--scenario", "single", "--seed", "-1", "-o", "{tmp}/r.md"], "--seed -1: expected >= 0"),
])
def test_bad_learning_arguments_are_refused_before_any_work(tmp_path, capsys, argv, message):
    """One line, exit 1, and before training or flying anything (nothing is written)."""
    def fill(text):
        return text.replace("{tmp}", str(tmp_path)).replace("{file}", cli.__file__)

    assert cli.main([fill(a) for a in argv]) == 1
    err = capsys.readouterr().err
    assert fill(message) in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


def test_a_failed_model_save_leaves_the_old_model_whole(tmp_path):
    from supervisor.learning.common.model_file import save_model

    out = tmp_path / "m.zip"
    out.write_bytes(b"the old model")

    class Broken:
        def save(self, fh):
            fh.write(b"half a new mod")
            raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space left"):
        save_model(Broken(), out)
    assert out.read_bytes() == b"the old model" and list(tmp_path.iterdir()) == [out]
