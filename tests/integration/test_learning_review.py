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
