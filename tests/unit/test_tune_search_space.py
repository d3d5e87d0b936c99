"""The research commands: the parts that need no training run (the tune study's search)."""

import argparse

import pytest

from supervisor.learning import cli, tune
from supervisor.learning.cli.ppo import train_settings


def _tune_args(*argv):
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["tune", *argv])
    return args, train_settings(args, args.timesteps)


def _search(args, base, n_trials):
    """n_trials of the study through tune's own study and search space (a stand-in score, no training)."""
    study = tune.open_study(args, base)
    study.optimize(lambda t: tune.sample_settings(t, base, args.tune_gains).learning_rate, n_trials=n_trials)
    return [tuple(sorted(t.params.items())) for t in study.trials]


def test_a_continued_study_tries_new_settings_and_what_one_run_would(tmp_path):
    """TPESampler(seed) restarted its random stream in every process: the same command continuing a study (after
    Ctrl-C, as docs/research.md says) re-tried the settings of its first trials, and machines sharing a study (which
    must share --seed) all tried the same ones. Seeded per trial number, a study run in two pieces tries the
    settings one run would have, all different."""
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    args, base = _tune_args("--seed", "4", "--tune-gains", "--storage", storage, "--study", "pieces")
    in_pieces = _search(args, base, 3)
    in_pieces = _search(args, base, 3)  # the same command again: it continues the study
    args, base = _tune_args("--seed", "4", "--tune-gains", "--storage", storage, "--study", "one-go")
    assert _search(args, base, 6) == in_pieces
    assert len(set(in_pieces)) == 6
    args, base = _tune_args("--seed", "5", "--tune-gains", "--storage", storage, "--study", "other-seed")
    assert _search(args, base, 6) != in_pieces


def test_evaluate_refuses_flags_that_would_do_nothing(tmp_path, capsys):
    """--reference-scaling without --reference, and --figures with --no-figures, were accepted and ignored: a
    report without what was asked for. Refused before any flight, in one line."""
    for argv, why in ((["--reference-scaling", "0.05"], "--reference-scaling sets the references' contract"),
                      (["--figures", "figs", "--no-figures"], "--figures DIR and --no-figures contradict")):
        assert cli.main(["evaluate", "--scenario", "single", "--single-legs", "1", "-o", str(tmp_path / "r.md"),
                         *argv]) == 1
        out, err = capsys.readouterr()
        assert err.startswith(f"supervisor evaluate: {why}") and "runs in" not in out, err
    assert list(tmp_path.iterdir()) == []


def test_evaluate_refuses_to_write_its_report_over_a_policy(tmp_path, capsys):
    """`--policy p.npz -o p.npz` (a slip of the -o) replaced the policy file by the markdown report after the
    flights. Refused before any flight; the policy stays."""
    import shutil
    from pathlib import Path

    policy = tmp_path / "p.npz"
    shutil.copy(Path(tune.__file__).resolve().parents[1] / "policies" / "evolved.npz", policy)
    before = policy.read_bytes()
    assert cli.main(["evaluate", "--policy", str(policy), "--scenario", "single", "--single-legs", "1",
                     "--no-figures", "-o", str(policy)]) == 1
    out, err = capsys.readouterr()
    assert err.startswith(f"supervisor evaluate: -o {policy}: is the policy file --policy {policy}"), err
    assert "runs in" not in out and policy.read_bytes() == before


def test_a_sigterm_stops_only_the_command_it_arrived_in():
    """Inside a command SIGTERM raises KeyboardInterrupt and leaves the flag the training loops check; once the
    command is over, the flag is gone: later work in the same process (a library user's flights) runs."""
    import os
    import signal

    import numpy as np
    import pytest

    from supervisor.learning import interrupt
    from supervisor.learning.batch import EpisodeConfig
    from supervisor.learning.fly import LegSpec, RunSpec, fly, pid_only

    with pytest.raises(KeyboardInterrupt), interrupt.stops_as_interrupt():
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):  # the handler runs at the next bytecode boundary
            interrupt.check()
    assert not interrupt.requested()
    start = np.array([0.0, 0.0, -30.0])
    run = RunSpec([LegSpec(start, start + np.array([5.0, 0.0, 0.0]))], start)
    assert fly([run], pid_only, EpisodeConfig(), settle_s=0.0)[0].completed


def test_a_ctrl_c_is_one_stop_with_sigterm_and_a_nested_context_keeps_it():
    """Ctrl-C sets the same flag as SIGTERM (a KeyboardInterrupt swallowed where it landed still stops the loops)
    and remembers which signal it was (the command's exit 130, not 143); a second one, while the partial
    result is saved, is not raised again; a context nested in the command's (tune's wait loop) neither
    installs its own handlers nor clears the stop on leaving."""
    import os
    import signal

    from supervisor.learning import interrupt

    before = signal.getsignal(signal.SIGINT)  # pytest's own, or a test runner's
    with interrupt.stops_as_interrupt():
        with interrupt.stops_as_interrupt(raise_at_once=False):
            try:
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(1000):
                    pass
            except KeyboardInterrupt:
                pass
            else:
                raise AssertionError("the outer context's handler did not raise")
        assert interrupt.requested() and interrupt.received_signal() == signal.SIGINT
        os.kill(os.getpid(), signal.SIGTERM)  # the second stop, while saving: no exception, the first is kept
        for _ in range(1000):
            pass
        assert interrupt.received_signal() == signal.SIGINT
    assert not interrupt.requested() and interrupt.received_signal() is None
    assert signal.getsignal(signal.SIGINT) is before


def test_a_study_that_minimises_is_refused(tmp_path):
    """Optuna loads an existing study with its own direction: continuing a minimising study of the same name
    (another tool's) ranked the worst policies best and wrote them to best.yaml. Refused, with the reason."""
    import optuna
    import pytest

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    optuna.create_study(study_name="shared", storage=storage, direction="minimize")
    args, base = _tune_args("--storage", storage, "--study", "shared")
    with pytest.raises(ValueError, match="study 'shared' in .* minimises its objective; tune maximises the reward"):
        tune.open_study(args, base)


def test_a_trial_that_diverges_is_pruned_and_the_study_goes_on(tmp_path, capsys):
    """A trial whose policy went NaN raised torch's ValueError out of the objective: Optuna marks the trial failed
    and re-raises, so one bad setting ended the whole study with a tensor dump. It is pruned instead."""
    import optuna

    storage = f"sqlite:///{tmp_path / 'study.db'}"
    argv = ["--trials", "1", "--timesteps", "1024", "--n-envs", "4", "--storage", storage, "--study", "nan",
            "--out-dir", str(tmp_path / "out")]
    args, base = _tune_args(*argv)
    study = tune.open_study(args, base)
    study.enqueue_trial({"learning_rate": 50.0, "rollout_steps": 128}, skip_if_exists=False)  # far outside its range
    assert cli.main(["tune", *argv]) == 1
    err = capsys.readouterr().err
    assert err.splitlines()[-1] == "supervisor tune: no trial completed (all pruned or failed); nothing to write", err
    assert "tensor(" not in err  # (Optuna's own log line of the pruning goes wherever its handler was set up)
    (trial,) = optuna.load_study(study_name="nan", storage=storage).trials
    assert trial.state == optuna.trial.TrialState.PRUNED and trial.user_attrs["diverged_after_steps"] > 0


def test_workers_share_the_trials_and_each_needs_one(tmp_path, capsys):
    assert tune.worker_shares(7, 3) == [3, 2, 2] and tune.worker_shares(2, 1) == [2]
    db = tmp_path / "study.db"
    for argv, why in ((["--trials", "2", "--workers", "3"], "--trials 2 with --workers 3: every worker needs at "
                       "least one trial"), (["--workers", "0"], "--workers 0: expected >= 1")):
        assert cli.main(["tune", *argv, "--storage", f"sqlite:///{db}", "--out-dir", str(tmp_path / "o")]) == 1
        assert capsys.readouterr().err.startswith(f"supervisor tune: {why}")
    assert not db.exists()  # refused before the study is made


@pytest.mark.filterwarnings("ignore::optuna.exceptions.ExperimentalWarning")
def test_a_trial_whose_worker_died_is_failed_and_run_again(tmp_path, monkeypatch):
    """A worker killed outright (SIGKILL, a lost machine) left its trial RUNNING in the shared study for ever.
    The storage's heartbeat fails it once it is silent for the grace period, and the next trial re-runs its
    settings."""
    import time

    import optuna

    monkeypatch.setattr(tune, "GRACE_S", 1.0)
    args, base = _tune_args("--storage", f"sqlite:///{tmp_path / 'study.db'}", "--study", "dead")
    study = tune.open_study(args, base)
    dead = study.ask()
    settings = tune.sample_settings(dead, base, False)
    study._storage.record_heartbeat(dead._trial_id)  # what a worker's running trial does, then it died
    end = time.monotonic() + 10
    while study.trials[0].state == optuna.trial.TrialState.RUNNING:
        assert time.monotonic() < end, "the dead worker's trial was never failed"
        time.sleep(0.1)
        optuna.storages.fail_stale_trials(study)  # as every worker does before its next trial
    study.optimize(lambda t: tune.sample_settings(t, base, False).learning_rate, n_trials=1)
    first, retry = study.trials
    assert first.state == optuna.trial.TrialState.FAIL and retry.state == optuna.trial.TrialState.COMPLETE
    assert retry.params == first.params and retry.value == settings.learning_rate
