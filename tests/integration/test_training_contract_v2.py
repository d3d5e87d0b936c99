"""A short PPO run on contract v2 through the command line: the exported policy is a v2 file that numpy flies."""

import numpy as np

from supervisor.learning import cli
from supervisor.learning.common.model_file import load_model
from supervisor.learning.export import max_export_error
from supervisor.observation import V2_NAMES
from supervisor.policy import NumpyPolicy


def test_train_on_contract_v2_exports_a_v2_policy(tmp_path):
    model, npz = tmp_path / "v2.zip", tmp_path / "v2.npz"
    rc = cli.main(["train", "--contract-version", "2", "--start", "chain", "--wind", "0-5@0-360", "--timesteps",
                   "1024", "--seed", "1", "--n-envs", "8", "--n-steps", "512", "--no-progress", "--scaling-factor",
                   "0.015", "-o", str(model), "--export", str(npz)])
    assert rc == 0
    policy = NumpyPolicy.load(npz)
    assert policy.contract.version == 2 and policy.contract.observation_names == V2_NAMES
    assert policy.weights[0].shape[1] == 26
    sb3, meta = load_model(model)
    assert sb3.observation_space.shape == (26,) and meta["contract"]["version"] == 2
    assert max_export_error(sb3, policy) < 1e-6
    assert "--contract-version 2" in policy.metadata.command
    assert np.all(np.abs(policy.act(np.zeros(26))) <= 1.0)
