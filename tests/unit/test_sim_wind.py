"""Wind models: one common method, heading convention, seeded Dryden-type gusts, wind as air speed."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from sim_bridge import wind
from sim_bridge.core import BatchSim


def _instances() -> list[object]:
    return [wind.NoWind(), wind.ConstantForceWind(5.0, 1.0), wind.ConstantSpeedWind(3.0, 2.0),
            wind.DrydenGusts(1.0, seed=1), wind.SumWind(wind.ConstantForceWind(1.0, 0.0), wind.DrydenGusts(0.5))]


def test_every_wind_model_has_the_one_update_method() -> None:
    instances = _instances()
    assert {type(m) for m in instances} == set(wind.WIND_MODELS)  # every class is covered
    for model in instances:
        sig = inspect.signature(model.update)
        assert list(sig.parameters) == ["t_s", "position_ned_m"], type(model)
        out = model.update(0.05, np.zeros(3))
        assert isinstance(out, wind.WindSample)
        assert out.force_ned_n.shape == (3,) and out.air_velocity_ned_mps.shape == (3,)
        assert np.all(np.isfinite(out.force_ned_n)) and np.all(np.isfinite(out.air_velocity_ned_mps))


@pytest.mark.parametrize("heading_deg, expect", [(0, (-5, 0)), (90, (0, -5)), (180, (5, 0)), (270, (0, 5))])
def test_force_comes_from_the_heading(heading_deg: float, expect: tuple[float, float]) -> None:
    # SIM_WIND_DIR convention: wind FROM north pushes the vehicle south
    f = wind.ConstantForceWind(5.0, math.radians(heading_deg)).update(0.0, np.zeros(3)).force_ned_n
    assert np.allclose(f, [*expect, 0.0], atol=1e-12)
    sim = BatchSim(1)
    sim.set_wind(force_n=5.0, from_heading_rad=math.radians(heading_deg))
    sim.step(1)
    assert np.allclose(sim.wind_force_ned_n[0], [*expect, 0.0], atol=1e-12)


def test_wind_changeable_at_any_instant() -> None:
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_wind(force_n=5.0, from_heading_rad=0.0)
    sim.step(3)
    sim.set_wind(force_n=2.0, from_heading_rad=math.pi / 2)
    sim.step(1)
    assert np.allclose(sim.wind_force_ned_n[0], [0.0, -2.0, 0.0], atol=1e-12)


def test_dryden_gusts_statistics_and_seed() -> None:
    # by hand: a discrete Gauss-Markov process with a = exp(-dt/tau) has unit variance and autocorrelation
    # exp(-lag/tau); horizontal tau = 2 s, so the correlation at a 2 s lag is e^-1 = 0.368; rms = intensity.
    g = wind.DrydenGusts(2.0, seed=4, index=0)
    xs = np.array([g.update(0.01 * k, np.zeros(3)).force_ned_n for k in range(1, 200001)])
    assert np.std(xs[:, 0]) == pytest.approx(2.0, rel=0.1)
    assert np.std(xs[:, 2]) == pytest.approx(2.0 * wind.GUST_VERTICAL_RATIO, rel=0.1)
    x = xs[:, 0] - xs[:, 0].mean()
    lag = 200
    rho = float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))
    assert rho == pytest.approx(math.exp(-1.0), abs=0.08)
    again = wind.DrydenGusts(2.0, seed=4, index=0)
    assert np.array_equal(again.update(5.0, np.zeros(3)).force_ned_n, xs[499])
    other = wind.DrydenGusts(2.0, seed=4, index=1)
    assert not np.array_equal(other.update(5.0, np.zeros(3)).force_ned_n, xs[499])


def test_batch_gusts_are_the_wind_models_gusts() -> None:
    # one implementation: BatchSim vehicle i's gusts equal DrydenGusts(seed, i) step for step
    sim = BatchSim(3, seed=9)
    sim.set_turbulence(intensity=1.5)
    models = [wind.DrydenGusts(1.5, seed=9, index=i) for i in range(3)]
    for k in range(1, 40):
        sim.step(1)
        for i, m in enumerate(models):
            assert np.array_equal(sim.wind_force_ned_n[i], m.update(0.01 * k, np.zeros(3)).force_ned_n)


def test_wind_given_as_speed_makes_force_through_drag() -> None:
    # by hand: the airframe's linear drag is 0.5 N per m/s horizontally, so 10 m/s of wind is 5 N on a
    # vehicle at rest, and holding position takes the 5 N lean: atan(5 / (10.66 * 9.81)) = 2.737 deg
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_wind_speed(speed_mps=10.0, from_heading_rad=math.pi / 2)
    sim.step(2500)
    assert np.linalg.norm(sim.position_ned_m[0, :2]) < 0.1
    assert math.degrees(sim.euler_rad[0, 0]) == pytest.approx(2.737, abs=0.03)  # rolls right, into the east wind


def test_bad_wind_values_rejected() -> None:
    with pytest.raises(ValueError, match="force"):
        wind.ConstantForceWind(-1.0, 0.0)
    with pytest.raises(ValueError, match="speed"):
        wind.ConstantSpeedWind(float("nan"), 0.0)
    with pytest.raises(ValueError, match="intensity"):
        wind.DrydenGusts(-2.0)
