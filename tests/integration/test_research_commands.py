"""The research commands (train, evolve, evaluate, tune, export) as a user meets them: real CLI processes, real
short runs, real signals and real write failures."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _cli(*args, cwd, preexec_fn=None, **kw):
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.Popen([sys.executable, "-m", "supervisor.learning.cli", *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn, **kw)


def _wait_for(condition, deadline_s, what):
    end = time.monotonic() + deadline_s
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {deadline_s} s waiting for {what}")
        time.sleep(0.05)


def _stop(proc):
    if proc.poll() is None:
        proc.kill()
    return proc.communicate(timeout=30)


def test_sigterm_keeps_what_was_learnt_like_ctrl_c(tmp_path):
    """SIGTERM (a batch scheduler's, systemd's, `kill`'s) killed a training run outright: all it had learnt lost,
    no NAME_interrupted.zip. It is handled as Ctrl-C: the partial model is kept, exportable, exit 143."""
    model = tmp_path / "run.zip"
    proc = _cli("train", "--timesteps", "10000000", "--n-envs", "4", "--n-steps", "64", "--checkpoint-every", "256",
                "--no-progress", "-o", model, cwd=tmp_path)
    try:
        # a checkpoint on disk: learning is under way
        _wait_for(lambda: any((tmp_path / "run_checkpoints").glob("*.zip")) or proc.poll() is not None, 120,
                  "the first checkpoint")
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    partial = tmp_path / "run_interrupted.zip"
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM)" in err and str(partial.name) in err, err
    assert partial.is_file() and not model.exists()
    from supervisor.learning.export import export

    policy, _ = export(partial, tmp_path / "partial.npz")
    assert policy.metadata.extra["interrupted"] is True


def test_an_output_that_is_a_directory_is_refused_before_any_work(tmp_path, capsys):
    """`-o runs/` (a directory) or `--export` onto one was found only when the result was renamed into place,
    after all the training or flights ("[Errno 21] Is a directory: 'x.zip.tmp' -> 'x.zip'"); a file where the
    checkpoints' or figures' directory goes, at the first checkpoint or figure. Now refused up front."""
    from supervisor.learning import cli

    for name in ("d.zip", "d.npz", "d.md"):
        (tmp_path / name).mkdir()
    (tmp_path / "m_checkpoints").touch()
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "figures").touch()
    train = ["train", "--timesteps", "64", "--n-envs", "2", "--n-steps", "32", "--no-progress"]
    d = "is a directory, expected a file name"
    for argv, why in (
            (train + ["-o", tmp_path / "d.zip"], f"-o {tmp_path / 'd.zip'}: {d}"),
            (train + ["-o", tmp_path / "m.zip", "--export", tmp_path / "d.npz"], f"--export {tmp_path / 'd.npz'}: {d}"),
            (train + ["-o", tmp_path / "m.zip", "--checkpoint-every", "32"],
             "--checkpoint-every (into m_checkpoints/): cannot write there"),
            (["evaluate", "--scenario", "single", "--single-legs", "1", "--no-figures", "-o", tmp_path / "d.md"],
             f"-o {tmp_path / 'd.md'}: {d}"),
            (["evaluate", "--scenario", "single", "--single-legs", "1", "-o", tmp_path / "r" / "results.md"],
             "(its figures/ beside it): cannot write there"),
            (["export", tmp_path / "d.zip", "-o", tmp_path / "p.npz"], f"{tmp_path / 'd.zip'}: is a directory, not a "
             "model file"),
            (["export", tmp_path / "m.zip", "-o", tmp_path / "d.npz"], f"-o {tmp_path / 'd.npz'}: {d}")):
        assert cli.main([str(a) for a in argv]) == 1, argv
        out, err = capsys.readouterr()
        assert err.startswith(f"supervisor {argv[0]}: ") and why in err, (argv, err)
        assert "trained" not in out and "runs in" not in out, (argv, out)  # no work was done first
    assert not (tmp_path / "m.zip").exists()


def _file_size_limit(limit_bytes):
    """preexec_fn: the child may write no file beyond ``limit_bytes`` (a full disk, for real): writes past it
    fail with EFBIG (SIGXFSZ ignored, else it would kill the child)."""
    import resource

    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return apply


# tune's writer of best.yaml / best.parm on a study holding one completed trial, with the settings the command
# line gives; a failure ends as the CLI's own (one line, exit 1)
_TUNE_WRITE_BEST = """
import argparse, sys
import optuna
from optuna.distributions import FloatDistribution
from supervisor.learning import cli, tune
from supervisor.learning.cli.ppo import train_settings
parser = argparse.ArgumentParser()
cli.register(parser.add_subparsers())
args = parser.parse_args(["tune", "--tune-gains", "--out-dir", sys.argv[1]])
study = optuna.create_study(direction="maximize")
study.add_trial(optuna.trial.create_trial(params={"learning_rate": 0.001, "PSC_VELXY_P": 2.5}, value=400.0,
    distributions={"learning_rate": FloatDistribution(1e-4, 1e-2, log=True), "PSC_VELXY_P": FloatDistribution(1, 4)}))
try:
    tune._write_best(study, study.trials, train_settings(args, args.timesteps), args, "supervisor tune ...")
except OSError as exc:
    print(f"supervisor tune: {exc}", file=sys.stderr)
    sys.exit(1)
"""


@pytest.mark.parametrize("command", ["evaluate", "tune"])
def test_a_failed_write_keeps_the_previous_results_whole(tmp_path, command):
    """evaluate's report and tune's best.yaml / best.parm were written in place: a write that failed part-way
    (here the disk full after 512 bytes) left them truncated, and tune's best.yaml of the new best trial beside a
    broken best.parm. Now each is written to a temporary and renamed: the previous files stay whole."""
    out = tmp_path / "out"
    out.mkdir()
    if command == "evaluate":
        previous = {out / "results.md": "# the previous report\n" * 10}
        args = ["evaluate", "--scenario", "single", "--single-legs", "1", "--no-figures", "-o", out / "results.md"]
    else:
        previous = {out / "best.yaml": "objective: 1.0\n" * 10, out / "best.parm": "PSC_VELXY_P,2.0\n" * 10}
        args = None  # a whole tune run trains for 10 s: its writer, as the end of a run and Ctrl-C call it, alone
    for path, text in previous.items():
        path.write_text(text)
    if args is not None:
        proc = _cli(*args, cwd=tmp_path, preexec_fn=_file_size_limit(512))
    else:
        proc = subprocess.Popen([sys.executable, "-c", _TUNE_WRITE_BEST, str(out)], cwd=tmp_path, text=True,
                                env={**os.environ, "PYTHONPATH": str(REPO), "PYTHONDONTWRITEBYTECODE": "1"},
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_file_size_limit(512))
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        _stop(proc)
    assert proc.returncode == 1 and "File too large" in err, err
    for path, text in previous.items():
        assert path.read_text() == text, path
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in previous)  # no temporary left behind


def test_a_report_naming_a_non_utf8_file_is_written(tmp_path):
    """A policy file whose name is not UTF-8 (its bytes reach Python as surrogate escapes) made the report's write
    fail after every flight ('surrogates not allowed'); the report now carries the name's own bytes."""
    import shutil

    from supervisor.learning import cli

    policy = tmp_path / os.fsdecode(b"evolved-\xff.npz")
    shutil.copy(REPO / "supervisor" / "policies" / "evolved.npz", policy)
    report = tmp_path / "results.md"
    assert cli.main(["evaluate", "--policy", str(policy), "--scenario", "single", "--single-legs", "1",
                     "--no-figures", "-o", str(report)]) == 0
    assert b"`evolved-\xff` (scaling factor 0.12)" in report.read_bytes()


def test_export_refuses_unusable_training_metadata_with_a_reason(tmp_path, capsys):
    """A PPO .zip whose training metadata lacks the contract (or holds one of the wrong types) ended `supervisor
    export` in a traceback (KeyError: 'contract', TypeError ...); now one line naming the file, exit 1."""
    from supervisor.learning import cli
    from supervisor.learning.sb3compat import hide_legacy_gym

    hide_legacy_gym()
    from stable_baselines3 import PPO

    from supervisor.learning.common.model_file import METADATA_ATTR
    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    env = BatchedWaypointVecEnv(1)
    for name, meta, why in (("no_contract", {"settings": {}}, "its training metadata has no policy contract"),
                            ("contract_str", {"contract": "20 m"}, "its training metadata has no policy contract"),
                            ("steps_u_str", {"contract": {"steps_u": "many"}}, "unusable training metadata"),
                            ("gains_list", {"contract": {}, "gains": [2.0]}, "unusable training metadata")):
        model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, device="cpu")
        setattr(model, METADATA_ATTR, meta)
        model.save(tmp_path / f"{name}.zip")
        assert cli.main(["export", str(tmp_path / f"{name}.zip"), "-o", str(tmp_path / f"{name}.npz")]) == 1
        err = capsys.readouterr().err
        assert err.startswith(f"supervisor export: {tmp_path / name}.zip: {why}"), err
        assert not (tmp_path / f"{name}.npz").exists()


def test_evaluate_interrupted_keeps_the_scenarios_flown(tmp_path):
    """Ctrl-C or SIGTERM during `evaluate` threw away every scenario already flown; now their report is written
    beside the requested one (NAME_interrupted.md, never over it), and the interrupted scenario is left out."""
    report = tmp_path / "results.md"
    proc = _cli("evaluate", "--scenario", "single", "--scenario", "square", "--single-legs", "2", "--square-starts",
                "20", "--no-figures", "-o", report, cwd=tmp_path)
    try:
        line = proc.stdout.readline()  # PID-only is the only controller: its line ends the first scenario
        assert line.startswith("single") and "runs in" in line, line + proc.stderr.read()
        proc.send_signal(signal.SIGTERM)  # while the square's 180 flights are in the air
        out, err = proc.communicate(timeout=60)
    finally:
        _stop(proc)
    partial = tmp_path / "results_interrupted.md"
    assert proc.returncode == 143, err
    assert f"after the scenarios single; their report is {partial}" in err, err
    assert "square" not in out and not report.exists()
    text = partial.read_text()
    assert "**Interrupted**: only the scenarios single were flown." in text
    assert "## Single legs" in text and "| no wind | pid |" in text and "## Square" not in text


def test_a_checkpoint_is_written_whole_or_not_at_all(tmp_path):
    """--checkpoint-every saved through SB3's CheckpointCallback, in place: a write that failed part-way (here the
    disk full after 64 kB; equally a Ctrl-C or SIGTERM landing in the save) left a truncated checkpoint .zip that
    `supervisor export` cannot read. Now each is written to a temporary and renamed, as the model is."""
    proc = _cli("train", "--timesteps", "5000", "--n-envs", "4", "--n-steps", "64", "--checkpoint-every", "256",
                "--no-progress", "-o", tmp_path / "run.zip", cwd=tmp_path, preexec_fn=_file_size_limit(64_000))
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        _stop(proc)
    assert proc.returncode == 1 and "File too large" in err, err
    assert list((tmp_path / "run_checkpoints").iterdir()) == []


def test_export_names_the_algorithm_of_another_sb3_zip(tmp_path, capsys):
    """A .zip that SB3's own TD3 or SAC wrote was unpickled as PPO and refused with SB3's constructor error
    ("TD3Policy.__init__() got an unexpected keyword argument 'use_sde'"); now it is named for what it is,
    before anything in it is unpickled."""
    from supervisor.learning import cli
    from supervisor.learning.sb3compat import hide_legacy_gym

    hide_legacy_gym()
    from stable_baselines3 import SAC, TD3

    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    env = BatchedWaypointVecEnv(1)
    for algorithm in (TD3, SAC):
        path = tmp_path / f"{algorithm.__name__}.zip"
        algorithm("MlpPolicy", env, buffer_size=100, device="cpu").save(path)
        assert cli.main(["export", str(path), "-o", str(tmp_path / "p.npz")]) == 1
        err = capsys.readouterr().err
        assert err.startswith(f"supervisor export: {path}: an SB3 {algorithm.__name__} model, not the PPO-format "
                              ".zip"), err


def test_train_says_when_no_episode_has_ended(tmp_path, capsys):
    """A run shorter than one episode reported 'mean return nan, reached nan %'; it says none has ended."""
    from supervisor.learning import cli

    assert cli.main(["train", "--timesteps", "32", "--n-envs", "1", "--n-steps", "32", "--no-progress", "-o",
                     str(tmp_path / "short.zip")]) == 0
    out = capsys.readouterr().out
    assert "(0 episodes)" in out and "no episode ended yet" in out and "nan" not in out, out


def test_training_leaves_no_sb3_folder_in_the_temp_dir(tmp_path, monkeypatch):
    """Without --tensorboard, SB3 made a new empty /tmp/SB3-<date-time> folder at every learn(): one per
    training run and tune trial (1,665 of them on this machine after a day of test runs)."""
    import tempfile

    from supervisor.learning import cli

    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    assert cli.main(["train", "--timesteps", "32", "--n-envs", "1", "--n-steps", "32", "--no-progress", "-o",
                     str(tmp_path / "ppo.zip")]) == 0
    assert cli.main(["td3", "--timesteps", "16", "--n-envs", "2", "--batch-size", "8", "--actor-warmup", "2",
                     "--validate-every", "16", "--validation-paths", "1", "--no-progress", "-o",
                     str(tmp_path / "td3.zip")]) == 0
    # torch's own per-user cache folder (torchinductor_<user>) is made once and reused, not one per run
    assert [p.name for p in temp.iterdir() if p.name.startswith("SB3-")] == []


def test_a_diverged_training_run_says_so_in_one_line(tmp_path, capsys):
    """PPO whose weights went NaN (a learning rate far too high) ended in torch's multi-line tensor dump
    ('Expected parameter loc ... found invalid values: tensor([[nan, ...') naming no cause; now one line that says
    the run diverged and what to change."""
    from supervisor.learning import cli

    assert cli.main(["train", "--timesteps", "4000", "--n-envs", "4", "--n-steps", "128", "--learning-rate", "50",
                     "--no-progress", "-o", str(tmp_path / "nan.zip")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("supervisor train: training diverged after ") and err.count("\n") == 1, err
    assert "try a lower --learning-rate than 50" in err and not (tmp_path / "nan.zip").exists()
