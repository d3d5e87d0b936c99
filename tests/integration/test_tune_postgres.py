"""`supervisor tune --workers N` on one study in a real PostgreSQL, as several machines would share it.

The server is the `pgserver` wheel's PostgreSQL (no system packages), started in the test's tmp dir and reached
over its unix socket only (it listens on no IP address). Run as root, pgserver runs postgres as a system user
`pgserver` that it creates with `useradd` (postgres refuses to run as root).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pgserver = pytest.importorskip("pgserver", reason="the dev extra's pgserver gives the test a real PostgreSQL")
pytest.importorskip("psycopg", reason="the train extra's PostgreSQL driver")

REPO = Path(__file__).resolve().parents[2]
TINY = ["--timesteps", "600", "--n-envs", "4"]  # as test_training's tune test


@pytest.fixture(scope="module")
def postgres_url(tmp_path_factory):
    server = pgserver.get_server(tmp_path_factory.mktemp("pg") / "data", cleanup_mode="stop")
    socket_dir = server.get_postmaster_info().socket_dir
    yield f"postgresql://postgres@/postgres?host={socket_dir}"  # psycopg, as tune reads postgresql://
    server.cleanup()


def _tune(*args, cwd):
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONDONTWRITEBYTECODE": "1"}
    # its own process group, as a command typed in a terminal: Ctrl-C goes to the whole group
    return subprocess.Popen([sys.executable, "-m", "supervisor.cli", "tune", *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(proc, timeout_s=240):
    try:
        return proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        raise


def _kill_group(proc):
    """SIGKILL to tune's whole process group: its workers too, which would otherwise train on, orphaned, and hold
    the pipes that communicate() reads open."""
    running = proc.poll() is None
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:  # nothing of it left
        pass
    if running:
        proc.communicate(timeout=30)


def _trials(url, study):
    import optuna

    from supervisor.learning.tune import rdb_storage

    return optuna.load_study(study_name=study, storage=rdb_storage(url)).trials


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_two_workers_share_a_study_in_postgresql_and_a_second_run_continues_it(postgres_url, tmp_path):
    import optuna
    import yaml

    out_dir = tmp_path / "best"
    run = ["--trials", "2", "--workers", "2", *TINY, "--storage", postgres_url, "--study", "ci", "--out-dir", out_dir]
    proc = _tune(*run, cwd=tmp_path)
    out, err = _finish(proc)
    assert proc.returncode == 0, err
    first = _trials(postgres_url, "ci")
    assert [t.state for t in first] == [optuna.trial.TrialState.COMPLETE] * 2
    # one trial from each worker process, none from the parent that wrote the results
    assert sorted(t.user_attrs["worker"] for t in first) == [0, 1]
    pids = {t.user_attrs["worker_pid"] for t in first}
    assert len(pids) == 2 and proc.pid not in pids
    assert len({tuple(sorted(t.params.items())) for t in first}) == 2  # each drew its own settings
    doc = yaml.safe_load((out_dir / "best.yaml").read_text())
    assert doc["storage"] == postgres_url and doc["best_trial"] in (0, 1)
    assert "2 complete / 2 trials" in out

    # the study continued from the same URL (here by one process: another machine's share, say)
    proc = _tune("--trials", "1", *run[4:], cwd=tmp_path)  # run[4:]: all but --trials 2 --workers 2
    out, err = _finish(proc)
    assert proc.returncode == 0, err
    assert "/ 3 trials" in out
    second = _trials(postgres_url, "ci")
    assert [t.number for t in second] == [0, 1, 2] and [t.params for t in second[:2]] == [t.params for t in first]
    assert second[2].state.is_finished() and second[2].state != optuna.trial.TrialState.FAIL  # complete or pruned
    assert second[2].user_attrs["worker_pid"] == proc.pid


@pytest.mark.parametrize("how", ["sigterm", "ctrl-c"])
def test_a_stop_ends_every_worker_and_leaves_no_trial_running(postgres_url, tmp_path, how):
    """SIGTERM to `tune --workers 2`, or a terminal's Ctrl-C (SIGINT to its whole process group), stops both
    workers; their running trials are recorded as failed, not left running for ever in the shared study."""
    import optuna

    study = f"stop-{how}"
    proc = _tune("--trials", "8", "--workers", "2", "--timesteps", "1000000", "--n-envs", "4", "--storage",
                 postgres_url, "--study", study, "--out-dir", tmp_path / "best", cwd=tmp_path)
    try:
        end = time.monotonic() + 120
        running = []
        while len(running) < 2:  # both workers are in a trial
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < end, "timed out waiting for both workers' first trials"
            time.sleep(0.2)
            try:
                trials = _trials(postgres_url, study)
            except KeyError:  # the study is not created yet
                continue
            running = [t for t in trials if t.state == optuna.trial.TrialState.RUNNING and "worker_pid" in t.user_attrs]
        if how == "sigterm":
            proc.send_signal(signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGINT)
        out, err = _finish(proc, timeout_s=90)
        left_alive = [t.user_attrs["worker_pid"] for t in running if _alive(t.user_attrs["worker_pid"])]
    finally:
        _kill_group(proc)  # whatever is left of it, so that no worker trains on after the test
    assert proc.returncode == (143 if how == "sigterm" else 130), err
    said = "terminated (SIGTERM)" if how == "sigterm" else "interrupted"
    assert f"supervisor tune: {said} before any trial completed; nothing written" in err, err
    assert not left_alive
    states = [t.state for t in _trials(postgres_url, study)]
    assert states == [optuna.trial.TrialState.FAIL] * 2, states
    assert not (tmp_path / "best" / "best.yaml").exists()
