"""BatchSim's API: batching, determinism, targets, arming, snapshots, input checking."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

import sim_bridge.kernel as kernel
from sim_bridge.core import BatchSim


def _scenario(sim: BatchSim, i0: int = 0) -> None:
    """Per-vehicle different starts, targets, winds and gusts; vehicle i of a batch gets scenario i0 + i."""
    for j in range(sim.n):
        k = i0 + j
        sim.reset(j, position_ned_m=[0.3 * k, -0.2 * k, -5.0 - 0.1 * k], velocity_ned_mps=[0.05 * (k % 5), 0, 0],
                  yaw_rad=0.1 * k, airborne=True)
        if k % 3 == 0:
            sim.set_target(j, position_ned_m=[5.0 + k, -3.0, -8.0], yaw_rad=0.5)
        elif k % 3 == 1:
            sim.set_target(j, velocity_ned_mps=[1.0, -0.5 * (k % 4), 0.2], yaw_rate_radps=0.2)
        else:
            sim.set_target(j, position_ned_m=[np.nan, np.nan, -6.0], velocity_ned_mps=[0.5, 0.5, 0.0])
        sim.set_wind(j, force_n=0.1 * (k % 7), from_heading_rad=0.4 * k)
        sim.set_turbulence(j, intensity=0.5 * (k % 2))


def test_batch_of_64_equals_64_single_runs_bit_for_bit() -> None:
    batch = BatchSim(64, seed=11)
    _scenario(batch)
    batch.step(150)
    for i in range(64):
        single = BatchSim(1, seed=11, stream_offset=i)
        _scenario(single, i0=i)
        single.step(150)
        assert np.array_equal(single.position_ned_m[0], batch.position_ned_m[i]), i
        assert np.array_equal(single.quaternion[0], batch.quaternion[i]), i
        assert np.array_equal(single.rotor_speed_radps[0], batch.rotor_speed_radps[i]), i
        assert np.array_equal(single.wind_force_ned_n[0], batch.wind_force_ned_n[i]), i


def test_same_seed_same_trajectory_other_seed_other_gusts() -> None:
    runs = []
    for seed in (3, 3, 4):
        sim = BatchSim(4, seed=seed)
        _scenario(sim)
        sim.set_turbulence(intensity=2.0)
        track = []
        for _ in range(50):
            sim.step(7)
            track.append(sim.position_ned_m)
        runs.append(np.array(track))
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_step_chunks_do_not_matter() -> None:
    a = BatchSim(3, seed=1)
    b = BatchSim(3, seed=1)
    _scenario(a)
    _scenario(b)
    a.step(300)
    for _ in range(300):
        b.step(1)
    assert np.array_equal(a.snapshot()["x"], b.snapshot()["x"])
    assert a.time_s == pytest.approx(3.0) and b.time_s == pytest.approx(3.0)


def test_snapshot_restore_replays_exactly() -> None:
    sim = BatchSim(5, seed=2)
    _scenario(sim)
    sim.step(120)
    snap = sim.snapshot()
    sim.step(200)
    first = sim.position_ned_m
    sim.restore(snap)
    assert sim.time_s == pytest.approx(1.2)
    sim.step(200)
    assert np.array_equal(sim.position_ned_m, first)
    with pytest.raises(ValueError, match="shape"):
        BatchSim(2).restore(snap)


def test_nan_axis_is_velocity_controlled() -> None:
    # LAND-style: xy held at a position, z follows 0.5 m/s down (by hand: 2 s -> 1 m lower, after the
    # jerk/accel-limited start)
    sim = BatchSim(1)
    sim.reset(position_ned_m=[2.0, 3.0, -10.0], airborne=True)
    sim.set_target(position_ned_m=[2.0, 3.0, np.nan], velocity_ned_mps=[0.0, 0.0, 0.5])
    assert np.isnan(sim.target_position_ned_m[0, 2])
    sim.step(400)
    assert sim.velocity_ned_mps[0, 2] == pytest.approx(0.5, abs=0.02)
    assert np.linalg.norm(sim.position_ned_m[0, :2] - [2.0, 3.0]) < 0.02


def test_velocity_target_then_brake_holds_the_stopping_point() -> None:
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(velocity_ned_mps=[3.0, 0.0, 0.0])
    sim.step(500)
    x_brake = sim.position_ned_m[0, 0]
    sim.brake()
    sim.step(600)
    # by hand: from 3 m/s at 2.5 m/s^2 the stopping distance is at least 3^2 / (2 * 2.5) = 1.8 m
    stop = sim.position_ned_m[0, 0]
    assert 1.8 < stop - x_brake < 4.0
    sim.step(500)
    assert abs(sim.position_ned_m[0, 0] - stop) < 0.05 and np.linalg.norm(sim.velocity_ned_mps[0]) < 0.01


def test_yaw_target_and_rate() -> None:
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(yaw_rad=math.pi / 2)
    sim.step(500)
    assert sim.euler_rad[0, 2] == pytest.approx(math.pi / 2, abs=0.01)
    sim.set_target(yaw_rate_radps=0.3)
    sim.step(1000)
    assert sim.rates_body_radps[0, 2] == pytest.approx(0.3, abs=0.01)
    sim.set_target(position_ned_m=[0.0, 0.0, -10.0])  # neither given -> held where it is
    sim.step(300)
    y = sim.euler_rad[0, 2]
    sim.step(300)
    assert abs(sim.euler_rad[0, 2] - y) < 1e-3
    with pytest.raises(ValueError, match="not both"):
        sim.set_target(yaw_rad=0.0, yaw_rate_radps=1.0)


def test_arm_takeoff_disarm_states() -> None:
    sim = BatchSim(2)
    assert not sim.armed.any() and sim.landed.all()
    sim.arm(0)
    assert list(sim.armed) == [True, False]
    sim.set_target(position_ned_m=[0.0, 0.0, -3.0])
    sim.step(800)
    assert not sim.landed[0] and sim.landed[1]  # the disarmed one does not lift
    assert sim.position_ned_m[0, 2] == pytest.approx(-3.0, abs=0.05) and sim.position_ned_m[1, 2] == 0.0
    sim.disarm(0)
    assert np.all(sim.rotor_command_radps[0] == 0.0)
    sim.step(300)  # falls and rests
    assert sim.landed[0] and sim.position_ned_m[0, 2] == 0.0


def test_velocity_body_and_euler_edges() -> None:
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], velocity_ned_mps=[1.0, 0.0, 0.0], yaw_rad=math.pi / 2,
              airborne=True)
    # heading east, moving north: the body sees the motion on its left (-y)
    assert np.allclose(sim.velocity_body_mps[0], [0.0, -1.0, 0.0], atol=1e-12)
    sim.reset(yaw_rad=math.pi, airborne=True)
    assert -math.pi <= sim.euler_rad[0, 2] < math.pi


@pytest.mark.parametrize("bad", [
    {"position_ned_m": [np.inf, 0.0, 0.0]},
    {"velocity_ned_mps": [np.nan, 0.0, 0.0]},
    {"accel_ned_mpss": [0.0, 0.0, np.inf]},
    {"yaw_rad": np.nan},
    {"position_ned_m": [1.0, 2.0]},
])
def test_bad_targets_rejected_and_nothing_changed(bad: dict) -> None:
    sim = BatchSim(1)
    before = sim.target_position_ned_m.copy()
    with pytest.raises(ValueError):
        sim.set_target(**bad)
    assert np.array_equal(sim.target_position_ned_m, before, equal_nan=True)


def test_bad_arguments_named() -> None:
    with pytest.raises(ValueError, match="n must be"):
        BatchSim(0)
    sim = BatchSim(2)
    with pytest.raises(IndexError):
        sim.arm(5)
    with pytest.raises(ValueError, match="boolean index"):
        sim.arm(np.array([True]))
    with pytest.raises(ValueError, match="force_n"):
        sim.set_wind(force_n=-1.0)
    with pytest.raises(ValueError, match="intensity"):
        sim.set_turbulence(intensity=np.nan)
    with pytest.raises(ValueError, match="n_steps"):
        sim.step(-1)
    with pytest.raises(ValueError, match="SIM_ATT_RATE_HZ"):
        BatchSim(1, {"SIM_ATT_RATE_HZ": 30.0})


def test_index_forms_select_the_same_vehicles() -> None:
    for idx, want in ((1, [1]), ([1, 3], [1, 3]), (slice(1, 4, 2), [1, 3]),
                      (np.array([False, True, False, True]), [1, 3]), (-1, [3])):
        sim = BatchSim(4)
        sim.arm(idx)
        assert list(np.flatnonzero(sim.armed)) == want


def test_set_params_keeps_state_and_changes_behaviour() -> None:
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(velocity_ned_mps=[5.0, 0.0, 0.0])
    sim.step(500)
    sim.set_params({"WPNAV_SPEED": 150.0})
    assert sim.params["WPNAV_SPEED"] == 150.0
    sim.step(800)
    assert np.linalg.norm(sim.velocity_ned_mps[0, :2]) == pytest.approx(1.5, abs=0.03)
    with pytest.raises(ValueError, match="PSC_NOPE"):
        sim.set_params({"PSC_NOPE": 1.0})


def _kernel_modules() -> dict[str, set[str]]:
    """Every sim_bridge module holding numba-cached functions that compile in other sim_bridge modules: its name
    and the files of the package it depends on (its sim_bridge imports, transitively)."""
    import ast
    from pathlib import Path

    package = Path(kernel.__file__).parent

    def imports(name: str) -> set[str]:
        tree = ast.parse((package / f"{name}.py").read_text(encoding="utf-8"))
        found = set()
        for node in tree.body:
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("sim_bridge."):
                found.add(node.module.split(".")[1])
            elif isinstance(node, ast.ImportFrom) and node.module == "sim_bridge":
                found.update(alias.name for alias in node.names)
        return {n for n in found if (package / f"{n}.py").exists()}

    out = {}
    for path in sorted(package.glob("*.py")):
        if "njit(cache=True" not in path.read_text(encoding="utf-8"):
            continue
        seen: set[str] = set()
        todo = list(imports(path.stem))
        while todo:
            name = todo.pop()
            if name not in seen:
                seen.add(name)
                todo.extend(imports(name))
        if seen:
            out[path.stem] = {f"{n}.py" for n in seen}
    return out


def test_every_kernel_lists_the_files_it_compiles_in() -> None:
    # a jitted function that calls (or bakes in constants of) another module must list that module's file
    modules = _kernel_modules()
    assert {"kernel", "autopilot", "attitude"} <= set(modules)
    for name, needs in modules.items():
        module = importlib.import_module(f"sim_bridge.{name}")
        listed = set(getattr(module, "KERNEL_SOURCE_FILES", ()))
        assert needs <= listed, f"sim_bridge/{name}.py: KERNEL_SOURCE_FILES lacks {sorted(needs - listed)}"


def test_kernel_source_digests_are_current() -> None:
    # numba caches a compiled function by its own file; the digests make dependency edits invalidate it.
    # Checked in dependency order (fewest files first), so each digest fixed leaves only later ones to fix.
    msg = "update KERNEL_SOURCES_SHA256 in sim_bridge/{} to {} (the cached compiled kernel would be stale)"
    modules = sorted(_kernel_modules().items(), key=lambda item: (len(item[1]), item[0]))
    for name, _ in modules:
        module = importlib.import_module(f"sim_bridge.{name}")
        want = kernel.sources_digest(module.KERNEL_SOURCE_FILES)
        assert module.KERNEL_SOURCES_SHA256 == want, msg.format(f"{name}.py", want)


def test_position_with_velocity_feed_forward_moves_the_target() -> None:
    # GUIDED pos+vel: the target itself advances at the given velocity; the vehicle follows it at that speed
    # (by hand: after 6 s at 1 m/s east from y = 0 the target is at y = 6 m)
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(position_ned_m=[0.0, 0.0, -10.0], velocity_ned_mps=[0.0, 1.0, 0.0])
    sim.step(600)
    assert sim.target_position_ned_m[0, 1] == pytest.approx(6.0, abs=1e-9)
    assert sim.velocity_ned_mps[0, 1] == pytest.approx(1.0, abs=0.02)
    assert abs(sim.position_ned_m[0, 1] - 6.0) < 0.3


def test_acceleration_only_target_accelerates() -> None:
    # accel only: feed-forward acceleration with a zero velocity target; the shaped velocity is what the
    # acceleration makes of it, so the vehicle moves in the acceleration's direction
    sim = BatchSim(1)
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.set_target(accel_ned_mpss=[0.5, 0.0, 0.0])
    sim.step(100)
    assert sim.velocity_ned_mps[0, 0] > 0.05
    assert np.all(sim.target_velocity_ned_mps[0] == 0.0)


def test_command_rotors_open_loop_and_back() -> None:
    # by hand: 8 rotors at 400 rad/s give 8 * 9.8419e-5 * 400^2 = 125.98 N against 104.57 N of weight:
    # (125.98 - 104.57) / 10.66 = 2.008 m/s^2 up (no drag at the start, level)
    from sim_bridge.core import SimOptions

    sim = BatchSim(1, options=SimOptions(motor_lag=False))
    sim.reset(position_ned_m=[0.0, 0.0, -10.0], airborne=True)
    sim.command_rotors(rotor_speed_radps=np.full(8, 400.0))
    sim.step(1)
    assert sim.accel_ned_mpss[0, 2] == pytest.approx(-(8 * 9.8419e-5 * 400.0**2 - 10.66 * 9.81) / 10.66, rel=1e-3)
    sim.command_rotors(rotor_speed_radps=None)  # back to the autopilot, holding where it is now
    sim.set_target(position_ned_m=[0.0, 0.0, -10.0])
    sim.step(1500)
    assert sim.position_ned_m[0, 2] == pytest.approx(-10.0, abs=0.05)
