"""Contract round trip: the observation the environment builds from the simulator's state equals the one the
daemon builds from the same state carried by MAVLink (LOCAL_POSITION_NED + ATTITUDE, float32 fields)."""

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from supervisor.learning.batch import EpisodeConfig, LegBatch
from supervisor.learning.wind import WindSpec
from supervisor.policy import build_observation


class _Buffer:
    def __init__(self):
        self.data = b""

    def write(self, b):
        self.data += b


def _through_mavlink(position, velocity, euler, rates, t_ms):
    """Encode the vehicle state as ArduPilot sends it, decode it as the daemon receives it."""
    out = _Buffer()
    tx = mavlink.MAVLink(out, srcSystem=1, srcComponent=1)
    tx.local_position_ned_send(t_ms, *position, *velocity)
    tx.attitude_send(t_ms, *euler, *rates)
    rx = mavlink.MAVLink(None)
    msgs = rx.parse_buffer(out.data)
    lp = next(m for m in msgs if m.get_type() == "LOCAL_POSITION_NED")
    att = next(m for m in msgs if m.get_type() == "ATTITUDE")
    return (np.array([lp.x, lp.y, lp.z]), np.array([lp.vx, lp.vy, lp.vz]),
            np.array([att.roll, att.pitch, att.yaw]), np.array([att.rollspeed, att.pitchspeed, att.yawspeed]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_simulator_and_mavlink_observations_agree(seed):
    legs = LegBatch(4, EpisodeConfig(wind=WindSpec.parse("0-5@0-360")), seed=seed)
    rng = np.random.default_rng(seed)
    legs.spawn_training(None, rng)
    for _ in range(6):
        legs.rl_step(rng.uniform(-1, 1, (4, 3)))
    obs_env = legs.observe()
    s = legs.sim
    for i in range(4):
        p, v, e, w = _through_mavlink(s.position_ned_m[i], s.velocity_ned_mps[i], s.euler_rad[i],
                                      s.rates_body_radps[i], int(1000 * s.time_s))
        obs_daemon = build_observation(p, v, e, w, legs.target_ned_m[i], legs.config.contract)
        # float32 carries ~7 digits: 50 m altitude -> ~4e-6 m, scaled by 1/20 m -> ~2e-7; angles ~1e-7 rad
        np.testing.assert_allclose(obs_daemon, obs_env[i], rtol=0, atol=2e-6)


def test_yaw_from_ardupilot_range_maps_to_the_same_observation():
    """ArduPilot may report yaw in [0, 2 pi); the contract wraps it, so 350 deg and -10 deg agree."""
    args = (np.zeros(3), np.array([1.0, 0.5, 0.0]), np.array([0.01, -0.02, np.radians(350)]), np.zeros(3),
            np.array([5.0, 0, 0]))
    from supervisor.policy import Contract

    a = build_observation(*args, Contract())
    b = build_observation(args[0], args[1], np.array([0.01, -0.02, np.radians(-10)]), args[3], args[4], Contract())
    np.testing.assert_allclose(a, b, atol=1e-6)
