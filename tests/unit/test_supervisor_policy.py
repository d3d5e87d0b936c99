"""The policy contract on the daemon's side (supervisor/policy.py): observation scaling and clipping, action
scaling, numpy inference, and the checks a policy file passes on load. Against numbers worked out by hand:
the other contract tests compare two calls of the same functions, which cannot catch a wrong formula."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from supervisor.config import validate
from supervisor.flight.preflight import contract_mismatch, load_policy
from supervisor.policy import (
    Contract,
    ContractError,
    NumpyPolicy,
    PolicyMetadata,
    build_observation,
    scale_observation,
    setpoint_from_action,
    unscale_observation,
    velocity_ned_to_body,
)

CONTRACT = Contract()  # box 20 m, scaling 0.12: reach 2.4 m; bounds +-20 m, +-3 m/s, +-pi/12, +-pi, +-pi/2


def _raw(**values: float) -> np.ndarray:
    names = ["x", "y", "z", "u", "v", "w", "roll", "pitch", "yaw", "p", "q", "r"]
    raw = np.zeros(12)
    for k, v in values.items():
        raw[names.index(k)] = v
    return raw


def test_observation_is_min_max_scaled_to_the_contract_bounds():
    obs = scale_observation(_raw(x=5.0, y=-20.0, z=20.0, u=1.5, v=-3.0, roll=math.pi / 24, pitch=-math.pi / 12,
                                 yaw=math.pi / 2, p=math.pi / 4, r=-math.pi / 2), CONTRACT)
    assert obs.dtype == np.float32 and obs.shape == (12,)
    np.testing.assert_allclose(obs, [0.25, -1.0, 1.0, 0.5, -1.0, 0.0, 0.5, -1.0, 0.5, 0.5, 0.0, -1.0], atol=1e-6)
    # asymmetric bounds: low -> -1, high -> +1, mid -> 0 (a formula that only works for symmetric bounds fails)
    lo, hi = np.arange(12.0), np.arange(12.0) + 4.0
    c = dataclasses.replace(CONTRACT, obs_low=tuple(lo), obs_high=tuple(hi))
    np.testing.assert_allclose(scale_observation(lo, c), -1.0)
    np.testing.assert_allclose(scale_observation(hi, c), 1.0)
    np.testing.assert_allclose(scale_observation(lo + 1.0, c), -0.5)
    np.testing.assert_allclose(unscale_observation(scale_observation(lo + 1.0, c), c), lo + 1.0, atol=1e-5)


def test_observation_beyond_the_bounds_is_clipped_and_nan_stays_nan():
    obs = scale_observation(_raw(x=45.0, y=-300.0, u=7.0, roll=0.9, p=-12.0), CONTRACT)
    np.testing.assert_array_equal(obs[[0, 1, 3, 6, 9]], [1.0, -1.0, 1.0, 1.0, -1.0])
    assert np.all(np.abs(obs) <= 1.0)
    bad = scale_observation(_raw(x=math.nan), CONTRACT)
    assert math.isnan(bad[0]) and np.all(np.isfinite(bad[1:]))  # the daemon must see it to fall back


def test_built_observation_is_position_error_body_velocity_attitude_and_rates():
    # heading east (yaw +90 deg), flying north at 1.5 m/s: the body sees the motion to its left (-v)
    obs = build_observation(np.array([3.0, -2.0, -12.0]), np.array([1.5, 0.0, 0.3]),
                            np.array([0.0, 0.0, math.pi / 2]), np.array([0.1, -0.2, 0.3]),
                            np.array([1.0, 2.0, -10.0]), CONTRACT)
    raw = unscale_observation(obs, CONTRACT)
    np.testing.assert_allclose(raw, [2.0, -4.0, -2.0, 0.0, -1.5, 0.3, 0.0, 0.0, math.pi / 2, 0.1, -0.2, 0.3],
                               atol=1e-5)
    # pitched nose up, flying forward: part of the forward speed shows as body-down velocity
    v_body = velocity_ned_to_body(np.array([0.0, 0.2, 0.0]), np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(v_body, [math.cos(0.2), 0.0, math.sin(0.2)], atol=1e-12)


def test_action_scales_to_box_times_scaling_factor_and_is_clipped():
    target = np.array([10.0, -5.0, -20.0])
    np.testing.assert_allclose(setpoint_from_action(target, np.array([1.0, -0.5, 0.25]), CONTRACT),
                               [12.4, -6.2, -19.4], atol=1e-12)
    np.testing.assert_allclose(setpoint_from_action(target, np.array([7.0, -3.0, 0.0]), CONTRACT),
                               [12.4, -7.4, -20.0], atol=1e-12)  # beyond [-1, 1]: the reach, no further
    c = Contract.with_box(10.0, scaling_factor=0.015)
    np.testing.assert_allclose(setpoint_from_action(np.zeros(3), np.ones(3), c), [0.15] * 3, atol=1e-12)


def _policy(scale: float = 1.0, seed: int = 0, contract: Contract = CONTRACT) -> NumpyPolicy:
    rng = np.random.default_rng(seed)
    weights = [scale * rng.normal(0, 1, (8, 12)), scale * rng.normal(0, 1, (3, 8))]
    biases = [rng.normal(0, 0.1, 8), rng.normal(0, 0.1, 3)]
    return NumpyPolicy(weights, biases, "tanh", PolicyMetadata(contract=contract, command="test", seed=seed))


def test_numpy_inference_is_the_mlp_with_its_output_clipped():
    policy = _policy(scale=0.2)
    rng = np.random.default_rng(1)
    obs = rng.uniform(-1, 1, (64, 12))
    w0, w1 = policy.weights
    b0, b1 = policy.biases
    expected = np.tanh(obs @ w0.T + b0) @ w1.T + b1  # linear output layer, tanh hidden
    np.testing.assert_allclose(policy.act(obs), np.clip(expected, -1, 1), atol=1e-12)
    np.testing.assert_allclose(policy.act(obs[3]), np.clip(expected[3], -1, 1), atol=1e-12)
    big = _policy(scale=50.0)  # saturating weights: raw outputs far beyond 1
    out = big.act(obs)
    assert np.abs(np.tanh(obs @ big.weights[0].T + big.biases[0]) @ big.weights[1].T).max() > 5
    assert np.all(np.abs(out) <= 1.0) and np.any(np.abs(out) == 1.0)


@pytest.mark.parametrize("weights, biases, activation, fragment", [
    ([np.full((3, 12), np.nan)], [np.zeros(3)], "tanh", "non-finite weights"),
    ([np.zeros((3, 12))], [np.array([0.0, np.inf, 0.0])], "tanh", "non-finite weights"),
    ([np.zeros((3, 11))], [np.zeros(3)], "tanh", "do not chain from 12"),
    ([np.zeros((8, 12)), np.zeros((3, 7))], [np.zeros(8), np.zeros(3)], "tanh", "do not chain from 8"),
    ([np.zeros((4, 12))], [np.zeros(4)], "tanh", "outputs 4 values"),
    ([np.zeros((3, 12))], [np.zeros(3)], "sigmoid", "unknown activation"),
    ([], [], "tanh", "at least one layer"),
    ([np.full((3, 12), "0.1")], [np.zeros(3)], "tanh", "weight dtype <U3 / bias dtype float64, not real numbers"),
    ([np.zeros((3, 12))], [np.zeros(3, complex)], "tanh", "bias dtype complex128, not real numbers"),
])  # fmt: skip
def test_unusable_networks_are_refused(weights, biases, activation, fragment):
    with pytest.raises(ContractError, match=fragment):
        NumpyPolicy(weights, biases, activation, PolicyMetadata(contract=CONTRACT))


def test_save_and_load_round_trip_with_hash(tmp_path: Path):
    path = tmp_path / "p.npz"
    policy = _policy(seed=4)
    policy.save(path)
    loaded = NumpyPolicy.load(path)
    assert loaded.sha256 == hashlib.sha256(path.read_bytes()).hexdigest() and loaded.source == str(path)
    assert loaded.metadata.contract == CONTRACT and loaded.metadata.seed == 4
    obs = np.random.default_rng(2).uniform(-1, 1, (16, 12))
    np.testing.assert_array_equal(loaded.act(obs), policy.act(obs))


def test_a_failed_save_keeps_the_old_file_and_leaves_no_temporary(tmp_path: Path):
    """A write that fails part-way (a full disk) left `p.npz.tmp` beside the intact old file."""
    import resource

    path = tmp_path / "p.npz"
    _policy(seed=4).save(path)
    before = path.read_bytes()
    big = _policy(seed=5)
    big.weights[0] = np.zeros((3, 12))
    big.metadata.extra["padding"] = "x" * 200_000  # far past the file size limit below
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, hard))
    try:
        with pytest.raises(OSError):
            big.save(path)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.npz"]


def _rewrite_metadata(path: Path, edit) -> None:
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["metadata"]))
    edit(meta)
    arrays["metadata"] = np.array(json.dumps(meta))
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


@pytest.mark.parametrize("edit, fragment", [
    (lambda m: m["contract"].update(version=3), "contract version 3 \\(this build understands 1, 2\\)"),
    (lambda m: m["contract"].update(rotor_count=8), "unknown contract fields: \\['rotor_count'\\]"),
    (lambda m: m["contract"].update(scaling_factor=1.5), "scaling_factor=1.5"),
    (lambda m: m["contract"].update(steps_u=0), "steps_u=0"),
    (lambda m: m["contract"].update(obs_low=[0.0] * 12, obs_high=[0.0] * 12), "high > low"),
    (lambda m: m["contract"].update(obs_low=[-1.0] * 11), "shape"),
    (lambda m: m.pop("contract"), "no 'contract' section"),
])  # fmt: skip
def test_a_file_whose_contract_is_not_understood_is_refused(tmp_path: Path, edit, fragment):
    path = tmp_path / "p.npz"
    _policy().save(path)
    _rewrite_metadata(path, edit)
    with pytest.raises(ContractError, match=fragment) as info:
        NumpyPolicy.load(path)
    assert str(info.value).startswith(str(path))


@pytest.mark.parametrize("field, value, fragment", [
    ("bounding_box_m", 10.0, "bounding_box_m 10 (config 20)"),
    ("scaling_factor", 0.12, "scaling_factor 0.12 (config 0.015)"),
    ("steps_u", 10, "steps_u 10 (config 31)"),
])  # fmt: skip
def test_a_contract_unlike_a_pinned_configuration_value_is_refused_on_load(tmp_path: Path, field, value, fragment):
    # the configuration sets the key (here to its default): that pins it (DESIGN.md section 2)
    config = validate({"policy": {field: {"bounding_box_m": 20.0, "scaling_factor": 0.015, "steps_u": 31}[field]}})
    expected = config.contract()
    assert contract_mismatch(expected, config) == ""
    contract = (Contract.with_box(value, scaling_factor=expected.scaling_factor) if field == "bounding_box_m"
                else dataclasses.replace(expected, **{field: value}))
    assert contract_mismatch(contract, config) == fragment
    path = tmp_path / "p.npz"
    _policy(contract=contract).save(path)
    with pytest.raises(ContractError, match="does not match the configuration") as info:
        load_policy(path, config)
    assert fragment in str(info.value)
    _policy(contract=expected).save(path)
    assert load_policy(path, config).contract == expected


@pytest.mark.parametrize("field, value", [("bounding_box_m", 10.0), ("scaling_factor", 0.12), ("steps_u", 10)])
def test_the_policy_files_contract_wins_over_configuration_defaults(tmp_path: Path, field, value):
    """A key the configuration leaves unset pins nothing: the file's contract flies (its own box, scaling, rate);
    another key set in the configuration does not pin this one."""
    other = "steps_u" if field != "steps_u" else "scaling_factor"
    for config in (validate({}), validate({"policy": {other: validate({}).policy[other]}})):
        contract = (Contract.with_box(value, scaling_factor=0.015) if field == "bounding_box_m"
                    else dataclasses.replace(config.contract(), **{field: value}))
        assert contract_mismatch(contract, config) == ""
        path = tmp_path / "p.npz"
        _policy(contract=contract).save(path)
        assert load_policy(path, config).contract == contract


@pytest.mark.parametrize("content", [b"", b"junk\n", b"\x93NUMPY\x01\x00 an .npy array, not an archive"])
def test_a_file_that_is_no_npz_archive_is_refused_as_such(tmp_path: Path, content: bytes):
    """numpy takes any non-zip for a pickle and says "you can load it unsafely using allow_pickle": the refusal
    an operator reads must say what the file is not, and never suggest that."""
    path = tmp_path / "p.npz"
    path.write_bytes(content)
    with pytest.raises(ContractError) as info:
        NumpyPolicy.load(path)
    assert str(info.value) == f"{path}: not a policy file (not an .npz archive; `supervisor export` writes one)"
