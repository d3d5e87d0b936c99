"""`supervisor evolve`: ES over the actor's weights, every candidate flying the same random paths.

Real parts: the batched simulator flies every candidate, the model is a real SB3 PPO file, the export check is
the one `supervisor export` runs."""

from pathlib import Path

import numpy as np
import pytest

from supervisor.learning import cli
from supervisor.learning.evolve import (
    Adam,
    EvolveSettings,
    centred_ranks,
    es_gradient,
    evolve,
    population_fitness,
)
from supervisor.learning.fly import fly, pid_only
from supervisor.policy import NumpyPolicy

SHAPES = [(8, 12), (8, 8), (3, 8)]  # a small actor: 12 -> 8 -> 8 -> 3
N_WEIGHTS = sum(o * i + o for o, i in SHAPES)


def test_centred_ranks_and_the_es_gradient_climb_a_known_objective():
    np.testing.assert_allclose(centred_ranks(np.array([3.0, -1.0, 10.0])), [0.0, -0.5, 0.5])
    rng = np.random.default_rng(0)
    target = rng.normal(size=20)
    theta = np.zeros(20)
    adam = Adam(learning_rate=0.05)
    for _ in range(300):
        eps = rng.standard_normal((10, 20))
        f = lambda th: -np.sum((th - target) ** 2, axis=-1)  # noqa: E731
        theta = adam.ascend(theta, es_gradient(eps, f(theta + 0.1 * eps), f(theta - 0.1 * eps), 0.1))
    assert np.linalg.norm(theta - target) < 0.1 * np.linalg.norm(target)


def test_settings_refuse_what_es_cannot_use():
    with pytest.raises(ValueError, match="antithetic"):
        EvolveSettings(population=5)
    with pytest.raises(ValueError, match="sigma"):
        EvolveSettings(sigma=0.0)
    with pytest.raises(ValueError):
        EvolveSettings(wind="lots")


def test_random_paths_are_chained_legs_no_longer_than_the_box():
    settings = EvolveSettings()
    runs = settings.paths(np.random.default_rng(3), 20)
    again = settings.paths(np.random.default_rng(3), 20)
    for run, same in zip(runs, again, strict=True):
        np.testing.assert_array_equal(run.position_ned_m, same.position_ned_m)
        assert len(run.legs) == settings.legs_per_path + 1
        for a, b in zip(run.legs, run.legs[1:], strict=False):
            np.testing.assert_array_equal(a.target_ned_m, b.start_ned_m)
        assert all(leg.length_m <= settings.bounding_box_m + 1e-9 for leg in run.legs[1:])
        assert 0 <= run.force_n <= 7


def test_every_candidate_flies_the_same_paths():
    """Common random numbers: identical candidates score identically, and an actor whose weights are all zero
    (action 0) scores exactly what PID-only scores on the same paths."""
    settings = EvolveSettings(paths_per_candidate=3, seed=2)
    config = settings.episode_config()
    runs = settings.paths(np.random.default_rng(5), 3)
    rng = np.random.default_rng(1)
    some = rng.normal(0, 0.3, N_WEIGHTS)
    candidates = np.stack([some, np.zeros(N_WEIGHTS), some])
    fitness, xte = population_fitness(candidates, SHAPES, runs, settings, config)
    assert fitness[0] == fitness[2] and xte[0] == xte[2]
    pid = [settings.fitness()(r) for r in fly(runs, pid_only, config, seed=settings.seed)]
    assert fitness[1] == pytest.approx(np.mean(pid), abs=1e-12)
    assert fitness[0] != fitness[1]


def test_evolve_command_writes_a_policy_the_daemon_can_fly(tmp_path):
    model, npz = tmp_path / "es.zip", tmp_path / "es.npz"
    rc = cli.main(["evolve", "--iterations", "2", "--population", "4", "--paths", "3", "--seed", "4",
                   "-o", str(model), "--export", str(npz), "--no-progress"])
    assert rc == 0
    policy = NumpyPolicy.load(npz)
    assert policy.metadata.command.startswith("supervisor evolve --iterations 2")
    assert policy.metadata.seed == 4 and policy.metadata.extra["settings"]["population"] == 4
    assert policy.contract.scaling_factor == 0.12
    # the same seed gives the same weights
    again = evolve(EvolveSettings(iterations=2, population=4, paths_per_candidate=3, seed=4), tmp_path / "b.zip")
    from supervisor.learning.export import export

    twin, _ = export(again.model_path, tmp_path / "b.npz")
    for w, v in zip(policy.weights, twin.weights, strict=True):
        np.testing.assert_array_equal(w, v)


def test_ctrl_c_keeps_the_weights_beside_the_output(tmp_path):
    """An interrupted run (KeyboardInterrupt from the progress hook after the second iteration) writes
    NAME_interrupted.zip with the weights of the last whole iteration, exportable, and never the output."""
    from supervisor.learning.export import export

    def progress(it, fitness, xte):
        if it == 2:
            raise KeyboardInterrupt

    output = tmp_path / "es.zip"
    settings = dict(population=2, paths_per_candidate=1, seed=5)
    with pytest.raises(KeyboardInterrupt, match="after 2 iterations.*es_interrupted.zip"):
        evolve(EvolveSettings(iterations=50, **settings), output, command="supervisor evolve …", progress=progress)
    assert not output.exists()
    policy, _ = export(tmp_path / "es_interrupted.zip", tmp_path / "es.npz")
    assert policy.metadata.extra["interrupted"] is True and policy.metadata.extra["iterations_done"] == 2
    whole = evolve(EvolveSettings(iterations=2, **settings), tmp_path / "two.zip")  # the same two iterations
    twin, _ = export(whole.model_path, tmp_path / "two.npz")
    for w, v in zip(policy.weights, twin.weights, strict=True):
        np.testing.assert_array_equal(w, v)


POLICIES = Path(__file__).resolve().parents[2] / "supervisor" / "policies"


def test_every_shipped_policy_names_the_command_and_seed_that_made_it():
    files = sorted(POLICIES.glob("*.npz"))
    assert {f.stem for f in files} >= {"nominal", "wind_5n_90", "evolved"}
    for f in files:
        meta = NumpyPolicy.load(f).metadata
        assert meta.command.startswith(("supervisor train ", "supervisor evolve ", "supervisor td3 ",
                                        "supervisor clone ")), (f.name, meta.command)
        assert f"--seed {meta.seed}" in meta.command, f.name


@pytest.mark.parametrize("name", ["evolved", "td3", "td3_v2"])
def test_shipped_path_trained_policy_beats_pid_only_off_the_axes(name):
    """The square turned by 30 deg in 5 N (paths `evolve` and `td3` never flew): every waypoint, less
    cross-track error."""
    from supervisor.learning.evaluate import build_conditions, controller_from_policy, evaluate, pid_controller

    policy = controller_from_policy(POLICIES / f"{name}.npz")
    conds = [c for c in build_conditions(["rotated"], 20.0, seed=0, rotated_starts=2)
             if c.force_n > 0 and c.heading_deg in (0, 90, 180)]
    ev = evaluate([pid_controller(policy.contract, policy.params), policy], conds, seed=0)
    runs = {n: [r for i in range(len(conds)) for r in ev.results[(i, n)]] for n in ev.controllers}
    assert all(r.completed for r in runs[name])
    xte = {n: np.mean([r.mean_xte_m for r in rs]) for n, rs in runs.items()}
    assert xte[name] < 0.85 * xte["pid"], xte


def test_evolve_flies_the_autopilot_gains_it_is_given(tmp_path):
    parm = tmp_path / "gains.parm"
    parm.write_text("PSC_VELXY_P 2.5\nPSC_POSXY_P 1.0\n")
    rc = cli.main(["evolve", "--iterations", "1", "--population", "2", "--paths", "1", "--params-file", str(parm),
                   "--param", "PSC_POSXY_P=1.5", "-o", str(tmp_path / "g.zip"), "--export", str(tmp_path / "g.npz"),
                   "--no-progress"])
    assert rc == 0
    gains = NumpyPolicy.load(tmp_path / "g.npz").metadata.gains
    assert gains["PSC_VELXY_P"] == 2.5 and gains["PSC_POSXY_P"] == 1.5  # --param overrides the file
    with pytest.raises(SystemExit, match="NAME=VALUE"):
        cli.main(["evolve", "--param", "PSC_POSXY_P", "-o", str(tmp_path / "h.zip")])


def test_evolve_starts_a_v2_actor_from_a_v1_policy_widened(tmp_path):
    """--contract-version 2 --init v1.npz: ES searches around the widened v1 actor (its 12 inputs' weights, zeros
    on the new ones) and writes a v2 policy; one small step away from it."""
    from supervisor.learning.common.actor import widened
    from supervisor.learning.evolve import EvolveSettings

    model, npz = tmp_path / "e.zip", tmp_path / "e.npz"
    rc = cli.main(["evolve", "--contract-version", "2", "--init", str(POLICIES / "td3.npz"), "--iterations", "1",
                   "--population", "2", "--paths", "2", "--seed", "3", "-o", str(model), "--export", str(npz),
                   "--no-progress"])
    assert rc == 0
    policy = NumpyPolicy.load(npz)
    start = widened(NumpyPolicy.load(POLICIES / "td3.npz"), EvolveSettings(contract_version=2).contract())
    assert policy.contract.version == 2 and policy.metadata.extra["settings"]["init"].endswith("td3.npz")
    for w, v in zip(policy.weights, start.weights, strict=True):
        assert np.abs(w - v).max() < 0.02  # one Adam step of 0.005 (and its weight decay)
    assert cli.main(["evolve", "--init", str(POLICIES / "nominal.npz"), "--iterations", "1", "-o",
                     str(tmp_path / "n.zip")]) == 1  # another contract's policy: refused with a reason
