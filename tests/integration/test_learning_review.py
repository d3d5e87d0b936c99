"""The research commands (train, evolve, evaluate, tune, export) as a user meets them: real CLI processes, real
short runs, real signals and real write failures."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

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
