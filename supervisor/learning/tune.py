"""Optuna search over PPO settings, the contract's scaling factor and steps_u, and optionally autopilot gains.

Objective: the mean total reward over held-out evaluation legs (>= 10; starts drawn from a seed no training
run uses, winds from the training spec), measured after each quarter of a trial's training so the median
pruner can stop poor trials early. Any Optuna RDB storage URL works (sqlite for one machine, PostgreSQL through
psycopg for several), and ``--workers N`` runs N processes on the study, so several machines and cores share one
search.
Writes the best settings as YAML and the best autopilot gains as an ArduPilot .parm, and prints the
parameter importances (the paper's Fig. 4).
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from supervisor.learning.train import TrainSettings

HELD_OUT_SEED_OFFSET = 1_000_003  # evaluation starts never coincide with training draws
# Gains searched with --tune-gains: (ArduPilot name, low, high), log-uniform, in ArduPilot units.
GAIN_SPACE = (
    ("PSC_POSXY_P", 0.5, 2.0),
    ("PSC_VELXY_P", 1.0, 4.0),
    ("PSC_VELXY_I", 0.2, 2.0),
    ("PSC_VELXY_D", 0.05, 1.0),
)


def sample_settings(trial: Any, base: TrainSettings, tune_gains: bool) -> TrainSettings:
    """The search space (the paper's Table 3 ranges, trimmed to what trains in minutes)."""
    params = dict(base.params)
    if tune_gains:
        for name, lo, hi in GAIN_SPACE:
            params[name] = trial.suggest_float(name, lo, hi, log=True)
    return replace(
        base,
        learning_rate=trial.suggest_float("learning_rate", 1e-4, 1e-2, log=True),
        batch_size=trial.suggest_categorical("batch_size", [64, 128, 256]),
        n_epochs=trial.suggest_int("n_epochs", 1, 5),
        # a rollout longer than the whole trial would train on one update only
        rollout_steps=trial.suggest_int("rollout_steps", min(256, max(base.timesteps // 2, 32)),
                                        max(min(4096, base.timesteps), 64), log=True),
        scaling_factor=trial.suggest_float("scaling_factor", 0.05, 0.5),
        steps_u=trial.suggest_int("steps_u", 5, 50),
        params=params,
    )


def evaluate_model(model: Any, settings: TrainSettings, n_episodes: int, seed: int) -> float:
    """Mean total reward of the model's deterministic policy over held-out single legs."""
    from supervisor.learning.evaluate import single_leg_runs
    from supervisor.learning.fly import fly

    cfg = settings.episode_config()
    rng = np.random.default_rng(seed + HELD_OUT_SEED_OFFSET)
    forces, headings = cfg.wind.sample(rng, n_episodes)
    runs = []
    for f, h in zip(forces, headings, strict=True):
        runs += single_leg_runs(1, settings.bounding_box_m, float(f), math.degrees(h), rng)

    def act(obs: np.ndarray) -> np.ndarray:
        return np.asarray(model.predict(obs.astype(np.float32), deterministic=True)[0], dtype=float)

    results = fly(runs, act, cfg, seed=seed + HELD_OUT_SEED_OFFSET)
    return float(np.mean([r.total_reward for r in results]))


def run_trial(trial: Any, base: TrainSettings, tune_gains: bool, eval_episodes: int, chunks: int = 4) -> float:
    import optuna
    import torch

    from supervisor.learning.train import build_model, stop_callback, weights_finite
    from supervisor.learning.vec_env import BatchedWaypointVecEnv

    torch.set_num_threads(1)
    settings = sample_settings(trial, base, tune_gains)
    env = BatchedWaypointVecEnv(settings.n_envs, settings.episode_config(), seed=settings.seed + trial.number)
    model = build_model(replace(settings, seed=settings.seed + trial.number), env)
    per_chunk = max(settings.timesteps // chunks, 1)
    score = -math.inf
    for k in range(chunks):
        try:
            model.learn(per_chunk, reset_num_timesteps=(k == 0), callback=stop_callback())
            diverged = not weights_finite(model)
        except ValueError:
            if weights_finite(model):
                raise
            diverged = True
        if diverged:
            # NaN weights (torch refuses their action mean, in training or in the evaluation) are a bad setting,
            # not a broken study: pruned, so that the study goes on (a failed trial ends it)
            trial.set_user_attr("diverged_after_steps", int(model.num_timesteps))
            raise optuna.TrialPruned(f"diverged after {model.num_timesteps} RL steps (weights no longer finite)")
        score = evaluate_model(model, settings, eval_episodes, settings.seed)
        trial.report(score, k)
        if trial.should_prune():
            raise optuna.TrialPruned()
    return score


SEARCHED = ("learning_rate", "batch_size", "n_epochs", "rollout_steps", "scaling_factor", "steps_u", "params")


def _check_same_base(study: Any, base: TrainSettings, args: argparse.Namespace) -> None:
    """A study holds trials of one task: continuing it with another base (wind, timesteps, reward, gains tuned
    or not ...) would rank unrelated runs together and write a best.yaml that names settings never searched.

    :raises ValueError: the study was run with a different base (the keys that differ are named)
    """
    import json

    fixed = {k: v for k, v in asdict(base).items() if k not in SEARCHED}
    fixed.update(base_params=base.params, tune_gains=bool(args.tune_gains), eval_episodes=args.eval_episodes)
    mine = json.loads(json.dumps(fixed, sort_keys=True, default=str))
    theirs = study.user_attrs.get("base")
    if theirs is None:
        if study.trials:
            raise ValueError(f"study {args.study!r} in {args.storage} has {len(study.trials)} trials but no record of "
                             "the settings they were run with: use another --study")
        study.set_user_attr("base", mine)
        return
    differ = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
    if differ:
        raise ValueError(f"study {args.study!r} in {args.storage} was run with other settings ("
                         + ", ".join(f"{k}: {theirs.get(k)!r} there, {mine.get(k)!r} now" for k in differ[:4])
                         + (" ..." if len(differ) > 4 else "") + "): use another --study")


def trial_seeded_sampler(seed: int) -> Any:
    """Optuna's TPE whose random draws for trial k come from a generator seeded by (seed, k).

    A TPESampler(seed) restarts its one random stream in every process: a study continued with the same command
    (after Ctrl-C, as docs/research.md says to) re-tried the settings of its first trials, and machines sharing a study
    (which must share the seed: it is part of the study's base) all tried the same ones. Seeded per trial number,
    every trial draws new settings, and a study run in pieces tries exactly what it would have tried in one go.
    """
    import optuna

    class TrialSeededTPESampler(optuna.samplers.TPESampler):
        def before_trial(self, study: Any, trial: Any) -> None:
            states = np.random.SeedSequence([seed, trial.number]).generate_state(2)
            # TPE's own stream and that of the random sampler it uses for its first trials (private in Optuna;
            # absent in another version, the sampler keeps its one stream)
            for holder, state in ((self, states[0]), (getattr(self, "_random_sampler", None), states[1])):
                lazy = getattr(holder, "_rng", None)
                if lazy is not None and hasattr(lazy, "rng"):
                    lazy.rng.seed(int(state))
            super().before_trial(study, trial)

    return TrialSeededTPESampler(seed=seed)


HEARTBEAT_S = 30.0  # a running trial's process records that it lives this often ...
GRACE_S = 120.0  # ... and a trial silent this long (its process or machine died) is failed and retried once


def rdb_storage(url: str) -> Any:
    """The Optuna storage of a --storage URL, shared safely by several processes and machines.

    ``postgresql://`` means psycopg (3), the driver the train extra installs (SQLAlchemy's default for it is
    psycopg2); connections are checked before use (a server restart or a dropped idle connection is not a failed
    trial); sqlite writers wait for each other rather than fail with "database is locked"; a trial whose worker
    died without a word (SIGKILL, a lost machine) is failed by the heartbeat and run again by another worker.
    """
    import warnings

    import optuna

    scheme, sep, rest = url.partition("://")
    if sep and scheme in ("postgresql", "postgres"):
        url = f"postgresql+psycopg://{rest}"
    engine_kwargs: dict[str, Any] = {"pool_pre_ping": True}
    if scheme.startswith("sqlite"):
        engine_kwargs["connect_args"] = {"timeout": 60}
    # Optuna >= 4.9 renamed the retry callback and its argument (the old names warn there, the new ones are absent
    # before)
    retry = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
    with warnings.catch_warnings():  # the heartbeat is "experimental" in Optuna: not worth a warning per run
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        on_stale = ({"heartbeat_stale_trial_callback": retry(max_retry=1)} if retry is not None
                    else {"failed_trial_callback": optuna.storages.RetryFailedTrialCallback(max_retry=1)})
        return optuna.storages.RDBStorage(url, engine_kwargs=engine_kwargs, heartbeat_interval=int(HEARTBEAT_S),
                                          grace_period=int(GRACE_S), **on_stale)


def open_study(args: argparse.Namespace, base: TrainSettings) -> Any:
    """Create or continue the study ``args.study`` in ``args.storage`` (refused if run with another base)."""
    import optuna

    try:
        study = optuna.create_study(study_name=args.study, storage=rdb_storage(args.storage), load_if_exists=True,
                                    direction="maximize", sampler=trial_seeded_sampler(base.seed),
                                    pruner=optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=1))
    except Exception as exc:  # SQLAlchemy URL/driver/connection errors, a missing database driver
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise ValueError(f"--storage {args.storage}: {type(exc).__name__}: {first}") from None
    # Optuna loads an existing study with its own direction(s), whatever create_study was told: a study that
    # minimises would rank the worst policies best
    if study.directions != [optuna.study.StudyDirection.MAXIMIZE]:
        raise ValueError(f"study {args.study!r} in {args.storage} "
                         + ("minimises its objective" if len(study.directions) == 1 else "has several objectives")
                         + "; tune maximises the reward: use another --study")
    _check_same_base(study, base, args)
    return study


def _objective(base: TrainSettings, args: argparse.Namespace, worker: int) -> Any:
    """The trial function; each trial records which worker (index, process, machine) ran it."""
    host, pid = socket.gethostname(), os.getpid()

    def objective(trial: Any) -> float:
        trial.set_user_attr("worker", worker)
        trial.set_user_attr("worker_pid", pid)
        trial.set_user_attr("host", host)
        return run_trial(trial, base, args.tune_gains, args.eval_episodes)

    return objective


def worker_shares(trials: int, workers: int) -> list[int]:
    """--trials split over --workers as evenly as whole trials allow (the first workers take one more).

    :raises ValueError: fewer trials than workers (a worker would have nothing to do)
    """
    if workers < 1:
        raise ValueError(f"--workers {workers}: expected >= 1")
    if trials < workers:
        raise ValueError(f"--trials {trials} with --workers {workers}: every worker needs at least one trial")
    return [trials // workers + (i < trials % workers) for i in range(workers)]


def _worker_main(args: argparse.Namespace, base: TrainSettings, worker: int, n_trials: int) -> None:
    """One worker process of ``tune --workers N``: its share of the trials on the shared study.

    Stopped by its parent only (SIGTERM, handled as Ctrl-C so that the running trial is recorded as failed, not
    left running): a terminal's Ctrl-C reaches the whole process group, and is ignored here so that the parent
    stops every worker the same way, once.
    """
    import signal

    from supervisor.learning import interrupt

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # the stop lands at the training's next safe point (interrupt.check), inside the trial, never inside one of
    # Optuna's database writes: interrupted there, the trial could not be recorded as failed and stayed RUNNING
    with interrupt.stops_as_interrupt([signal.SIGTERM], raise_at_once=False):
        try:
            study = open_study(args, base)
            study.optimize(_objective(base, args, worker), n_trials=n_trials, show_progress_bar=False)
        except KeyboardInterrupt:
            sys.exit(143)
        except ValueError as exc:
            print(f"supervisor tune: worker {worker}: {exc}", file=sys.stderr)
            sys.exit(1)


STOP_WAIT_S = 60.0  # a stopped worker records its running trial as failed within this, or is killed


def _stop_workers(procs: list[Any]) -> None:
    for p in procs:
        if p.is_alive():
            p.terminate()  # SIGTERM: the worker's KeyboardInterrupt
    end = time.monotonic() + STOP_WAIT_S
    for p in procs:
        if p.pid is None:  # never started
            continue
        p.join(max(end - time.monotonic(), 0.0))
        if p.is_alive():
            print(f"supervisor tune: worker pid {p.pid} did not stop within {STOP_WAIT_S:.0f} s; killed",
                  file=sys.stderr)
            p.kill()
            p.join()


def _run_workers(args: argparse.Namespace, base: TrainSettings, shares: list[int]) -> None:
    """Run the shares in as many spawned processes (fork is unsafe with torch's and numba's threads) and wait.

    :raises KeyboardInterrupt: Ctrl-C or SIGTERM here: every worker is stopped first
    :raises ValueError: a worker failed (its error is printed above); the others are stopped
    """
    import multiprocessing
    from multiprocessing.connection import wait

    from supervisor.learning import interrupt

    ctx = multiprocessing.get_context("spawn")
    plain = argparse.Namespace(**{k: v for k, v in vars(args).items() if not callable(v)})  # picklable: no func
    procs = [ctx.Process(target=_worker_main, args=(plain, base, i, n), name=f"tune-worker-{i}", daemon=True)
             for i, n in enumerate(shares)]
    failed: list[tuple[int, Any]] = []
    # the stop is also read from interrupt's flag each second: the KeyboardInterrupt a signal raises can be
    # swallowed where it lands (interrupt's docstring), and a stop lost here leaves every worker training on
    with interrupt.stops_as_interrupt():
        try:
            for p in procs:
                p.start()
            while not failed and any(p.exitcode is None for p in procs):
                wait([p.sentinel for p in procs if p.exitcode is None], timeout=1.0)  # and poll, in case one is missed
                interrupt.check()
                for p in procs:
                    p.join(0)  # reaps the ended ones (their exitcode set)
                failed = [(i, p) for i, p in enumerate(procs) if p.exitcode not in (None, 0)]
        except KeyboardInterrupt:
            _stop_workers(procs)
            raise
    if failed:
        _stop_workers(procs)
        i, p = failed[0]
        raise ValueError(f"worker {i} (pid {p.pid}) failed with exit code {p.exitcode} (its error is above); the other "
                         "workers were stopped; the trials completed are in the storage")


def tune(args: argparse.Namespace, base: TrainSettings, command: str = "") -> int:
    """Run (or continue) the study named ``args.study`` in ``args.storage``; writes best.yaml and best.parm.

    With ``args.workers`` > 1 the trials run in that many processes on the same study (each drawing its own
    settings: the sampler's draws for trial k come from (seed, k)); the results are written here, once, after all.
    """
    import optuna

    if args.eval_episodes < 10:
        raise ValueError(f"--eval-episodes {args.eval_episodes}: the objective needs at least 10 held-out legs")
    if args.trials < 1:
        raise ValueError(f"--trials {args.trials}: expected >= 1")
    workers = getattr(args, "workers", 1)
    shares = worker_shares(args.trials, workers)
    study = open_study(args, base)  # created and its base checked once, before any worker starts
    try:
        if workers == 1:
            study.optimize(_objective(base, args, 0), n_trials=args.trials, show_progress_bar=False)
        else:
            _run_workers(args, base, shares)
    except KeyboardInterrupt:
        # Ctrl-C: the trials done are in the storage already; write the best of them, as a finished run would
        complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
        if not complete:
            raise KeyboardInterrupt("before any trial completed; nothing written") from None
        _write_best(study, complete, base, args, command)
        raise KeyboardInterrupt(f"after {len(study.trials)} trials; the best so far is in {args.out_dir} (the study "
                                f"continues with the same command)") from None
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        raise ValueError("no trial completed (all pruned or failed); nothing to write")
    _write_best(study, complete, base, args, command)
    return 0


def _write_best(study: Any, complete: list[Any], base: TrainSettings, args: argparse.Namespace, command: str) -> None:
    """best.yaml and best.parm of the study's best trial, and its parameter importances."""
    import optuna
    import yaml

    from mission.atomicfile import write_texts_atomic
    from sim_bridge.params import default_params, format_parm

    best = study.best_trial
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    gains = {name: best.params[name] for name, _, _ in GAIN_SPACE if name in best.params}
    best_settings = {k: v for k, v in best.params.items() if k not in gains}
    doc = {"study": args.study, "storage": args.storage, "best_trial": best.number, "objective": best.value,
           "objective_is": f"mean total reward over {args.eval_episodes} held-out legs",
           "settings": {**asdict(replace(base, params={})), **best_settings}, "gains": gains, "command": command}
    params = default_params()
    params.update(base.params)
    params.update(gains)
    parm = format_parm(params, header=[f"best of study {args.study} (trial {best.number}, objective "
                                       f"{best.value:.1f})", command])
    # both or neither, each whole: a failed write (a full disk, a second Ctrl-C) never leaves a truncated file
    # or a best.yaml of one trial beside the best.parm of another
    write_texts_atomic({out / "best.yaml": yaml.safe_dump(doc, sort_keys=False), out / "best.parm": parm})
    print(f"{len(complete)} complete / {len(study.trials)} trials; best #{best.number}: {best.value:.1f}")
    for k, v in best.params.items():
        print(f"  {k:16s} {v}")
    if len(complete) >= 2:
        try:
            importances = optuna.importance.get_param_importances(study)
        except (RuntimeError, ValueError) as exc:
            print(f"parameter importances unavailable: {exc}")
        else:
            print("parameter importances (optuna.importance default evaluator; the paper's Fig. 4):")
            for k, v in importances.items():
                print(f"  {k:16s} {v:.3f} {'#' * int(round(40 * v))}")
    print(f"wrote {out / 'best.yaml'} and {out / 'best.parm'}")
