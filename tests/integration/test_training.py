"""A real (short) PPO run through the command line, its export, and a seeded evaluation, end to end."""

import json
import math

import numpy as np
import pytest

from supervisor.learning import cli
from supervisor.learning.common.model_file import load_model
from supervisor.learning.evaluate import build_conditions, controller_from_policy, evaluate, pid_controller
from supervisor.learning.export import export, max_export_error, numpy_policy_from_model
from supervisor.policy import NumpyPolicy, build_observation


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("train")
    model = out / "tiny.zip"
    npz = out / "tiny.npz"
    rc = cli.main(["train", "--wind", "5@90", "--timesteps", "3000", "--seed", "3", "--n-envs", "8",
                   "--n-steps", "512", "--no-progress", "--checkpoint-every", "1600", "-o", str(model),
                   "--export", str(npz), "--tensorboard", str(out / "tb")])
    assert rc == 0
    return model, npz


def test_train_writes_model_checkpoint_and_policy(trained):
    model, npz = trained
    assert model.is_file() and npz.is_file()
    assert list((model.parent / "tiny_checkpoints").glob("*.zip"))
    events = list((model.parent / "tb").rglob("events.out.tfevents.*"))
    assert events and max(e.stat().st_size for e in events) > 100, events
    policy = NumpyPolicy.load(npz)
    meta = policy.metadata
    assert meta.seed == 3
    assert "--wind 5@90" in meta.command and "train" in meta.command
    assert meta.wind["alternatives"] == [{"force_n": [5.0, 5.0], "from_heading_deg": [90.0, 90.0]}]
    assert meta.contract.scaling_factor == 0.12 and meta.contract.steps_u == 31
    assert "PSC_VELXY_P" in meta.gains and "ATC_RAT_RLL_P" in meta.gains
    json.dumps(meta.extra)


def test_a_checkpoint_exports_like_the_final_model(trained, tmp_path):
    """--checkpoint-every files carry the training metadata as of their step (export refused them before)."""
    model, _ = trained
    checkpoint = model.parent / "tiny_checkpoints" / "tiny_1600_steps.zip"
    policy, err = export(checkpoint, tmp_path / "ck.npz")
    assert err <= 1e-6 and policy.metadata.seed == 3 and "--checkpoint-every 1600" in policy.metadata.command
    assert policy.metadata.extra["train_timesteps"] == 1600 and policy.metadata.extra["checkpoint"] is True
    assert "checkpoint" not in NumpyPolicy.load(trained[1]).metadata.extra  # the final model is no checkpoint


def test_numpy_inference_equals_sb3_deterministic(trained):
    model_path, npz = trained
    model, _ = load_model(model_path)
    policy = NumpyPolicy.load(npz)
    assert max_export_error(model, policy, n_samples=5000, seed=9) <= 1e-6
    # and on observations the simulator really produces
    rng = np.random.default_rng(0)
    obs = build_observation(rng.normal(0, 5, (200, 3)), rng.normal(0, 2, (200, 3)), rng.normal(0, 0.2, (200, 3)),
                            rng.normal(0, 0.3, (200, 3)), np.zeros(3), policy.contract)
    sb3, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(policy.act(obs), sb3, atol=1e-6, rtol=0)


def test_export_check_measures_the_copy_not_float32_rounding(trained):
    model_path, npz = trained
    model, _ = load_model(model_path)
    policy = numpy_policy_from_model(model, NumpyPolicy.load(npz).metadata)
    assert max_export_error(model, policy) <= 1e-12  # SB3's actor in float64: only the copy is measured
    assert max_export_error(model, policy, sb3_precision="float32") <= 1e-6
    policy.weights[-1][0, :] += 1e-5  # a copy that is off by little is still caught
    assert max_export_error(model, policy) > 1e-6
    with pytest.raises(ValueError, match="sb3_precision"):
        max_export_error(model, policy, sb3_precision="half")


def test_export_command_rejects_garbage(tmp_path):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    assert cli.main(["export", str(bad), "-o", str(tmp_path / "x.npz")]) == 1


def test_evaluation_is_deterministic_with_a_seed(trained):
    _, npz = trained
    rl = controller_from_policy(npz)
    ctls = [pid_controller(rl.contract, rl.params), rl]
    a = evaluate(ctls, build_conditions(["single", "square"], 20.0, seed=5, single_n=4, square_starts=1), seed=5)
    b = evaluate(ctls, build_conditions(["single", "square"], 20.0, seed=5, single_n=4, square_starts=1), seed=5)
    assert a.results.keys() == b.results.keys()
    for key in a.results:
        assert [r.total_reward for r in a.results[key]] == [r.total_reward for r in b.results[key]]
        assert [r.mean_xte_m for r in a.results[key]] == [r.mean_xte_m for r in b.results[key]]
    c = evaluate(ctls, build_conditions(["single"], 20.0, seed=6, single_n=4), seed=6)
    assert [r.total_reward for r in c.results[(0, "pid")]] != [r.total_reward for r in a.results[(0, "pid")]]


def test_evaluate_command_writes_report(trained, tmp_path):
    _, npz = trained
    out = tmp_path / "results.md"
    rc = cli.main(["evaluate", "--policy", str(npz), "--scenario", "single", "--single-legs", "4",
                   "-o", str(out)])
    assert rc == 0
    text = out.read_text()
    assert "| no wind | pid |" in text and "| no wind | tiny |" in text
    assert (tmp_path / "figures" / "reward_density.png").is_file()


def test_tune_runs_a_study_and_writes_best_settings_and_parm(tmp_path, capsys):
    import yaml

    from sim_bridge.params import read_parm

    db = tmp_path / "study.db"
    out = tmp_path / "best"
    rc = cli.main(["tune", "--trials", "2", "--timesteps", "600", "--n-envs", "4", "--storage", f"sqlite:///{db}",
                   "--study", "ci", "--tune-gains", "--out-dir", str(out)])
    assert rc == 0
    doc = yaml.safe_load((out / "best.yaml").read_text())
    assert doc["objective_is"].startswith("mean total reward over 10 held-out legs")
    assert math.isfinite(doc["objective"]) and 0 < doc["settings"]["scaling_factor"] <= 0.5
    parm = read_parm(out / "best.parm")
    assert parm["PSC_VELXY_P"] == pytest.approx(doc["gains"]["PSC_VELXY_P"], rel=1e-6)
    assert "parameter importances" in capsys.readouterr().out
    # the same storage continues the study, with the same base settings only
    assert cli.main(["tune", "--trials", "1", "--timesteps", "600", "--n-envs", "4", "--storage", f"sqlite:///{db}",
                     "--study", "ci", "--tune-gains", "--out-dir", str(out)]) == 0
    assert "/ 3 trials" in capsys.readouterr().out
    for other in (["--wind", "3@0"], []):  # another wind; the gains no longer searched
        assert cli.main(["tune", "--trials", "1", "--timesteps", "600", "--n-envs", "4", "--storage",
                         f"sqlite:///{db}", "--study", "ci", "--out-dir", str(out), *other]
                        + ([] if not other else ["--tune-gains"])) == 1
        err = capsys.readouterr().err
        assert "study 'ci'" in err and "was run with other settings" in err and "use another --study" in err
    assert cli.main(["tune", "--storage", "notaurl", "--trials", "1", "--timesteps", "600"]) == 1
    assert "--storage notaurl:" in capsys.readouterr().err


def test_tune_interrupted_writes_the_best_trial_so_far(tmp_path, capsys, monkeypatch):
    """Ctrl-C during the second trial (raised inside it, where a SIGINT would land): exit 130, best.yaml and
    best.parm written from the completed first trial; with no completed trial, nothing is written."""
    import yaml

    from supervisor.learning import tune as tune_module

    real = tune_module.run_trial
    interrupt_at = [1]

    def ctrl_c_in_the_second(trial, *args, **kwargs):
        if trial.number == interrupt_at[0]:
            raise KeyboardInterrupt
        return real(trial, *args, **kwargs)

    monkeypatch.setattr(tune_module, "run_trial", ctrl_c_in_the_second)
    out = tmp_path / "best"
    args = ["tune", "--trials", "3", "--timesteps", "600", "--n-envs", "4", "--storage",
            f"sqlite:///{tmp_path / 'study.db'}", "--study", "ci", "--out-dir", str(out)]
    assert cli.main(args) == 130
    err = capsys.readouterr().err
    assert "interrupted after 2 trials" in err and str(out) in err, err
    doc = yaml.safe_load((out / "best.yaml").read_text())
    assert doc["best_trial"] == 0 and math.isfinite(doc["objective"])
    assert (out / "best.parm").is_file()
    interrupt_at[0] = 0
    empty = tmp_path / "none"
    assert cli.main(args[:-1] + [str(empty), "--study", "other"]) == 130
    assert "before any trial completed" in capsys.readouterr().err and not (empty / "best.yaml").exists()
