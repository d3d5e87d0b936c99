"""supervisor.authority on synthetic telemetry: fires on a lean pinned at ANGLE_MAX while the vehicle loses ground,
not on a brief gust at the limit, a saturated lean that still makes progress, an overshoot that is recovering,
or calm air."""

from __future__ import annotations

import math

import numpy as np
import pytest

from supervisor.authority import AuthorityLimits, AuthorityMonitor, angle_max_rad, lean_rad
from supervisor.config import ConfigError, validate

ANGLE_MAX = math.radians(15.0)
TARGET = np.array([10.0, 0.0, -10.0])
RATE_HZ = 20.0


def _fly(monitor: AuthorityMonitor, duration_s: float, lean_deg, closing_mps, start_n_m: float = 0.0,
         t0_s: float = 0.0, target: np.ndarray = TARGET) -> tuple[str | None, float]:
    """Samples at 20 Hz of a vehicle west of nothing, leaning (pitch) ``lean_deg(t)`` and moving north (toward
    ``target``) at ``closing_mps(t)``; returns the first verdict and when it came."""
    n = start_n_m
    for k in range(int(duration_s * RATE_HZ)):
        t = t0_s + k / RATE_HZ
        v = closing_mps(t)
        n += v / RATE_HZ
        why = monitor.update(t, 0.0, -math.radians(lean_deg(t)), np.array([v, 0.0, 0.0]), np.array([n, 0.0, -10.0]),
                             target)
        if why:
            return why, t
    return None, math.inf


def _monitor(**kw) -> AuthorityMonitor:
    return AuthorityMonitor(AuthorityLimits(ANGLE_MAX, **kw))


def test_fires_on_sustained_saturation_while_losing_ground():
    why, at = _fly(_monitor(), 10.0, lambda t: 15.0, lambda t: -0.4)
    assert why is not None and 3.0 <= at < 3.2, (why, at)
    assert "lean 15.0° or more of ANGLE_MAX 15.0° for 3.0 s while losing 0.40 m/s" in why, why


def test_fires_when_pinned_without_progress():
    """Exactly 100 % of ANGLE_MAX: the vehicle holds where it is but cannot move toward the target."""
    why, _ = _fly(_monitor(), 10.0, lambda t: 14.9, lambda t: 0.02)
    assert why is not None and "closing only 0.02 m/s" in why, why


def test_brief_gust_at_the_limit_does_not_fire():
    gust = lambda t: 15.0 if 1.0 <= t % 5.0 < 3.5 else 10.0  # 2.5 s at the limit, every 5 s  # noqa: E731
    why, _ = _fly(_monitor(), 30.0, gust, lambda t: -0.5 if 1.0 <= t % 5.0 < 3.5 else 0.5)
    assert why is None, why


def test_saturated_lean_while_making_progress_does_not_fire():
    why, _ = _fly(_monitor(), 20.0, lambda t: 15.0, lambda t: 0.5, start_n_m=-20.0)
    assert why is None, why


def test_recovering_overshoot_does_not_fire():
    """A waypoint overshot downwind at 90 % of ANGLE_MAX: still moving away, but braking (~0.25 m/s² measured),
    and it comes back by itself within a few seconds."""
    why, _ = _fly(_monitor(), 8.0, lambda t: 15.0, lambda t: -1.0 + 0.25 * t)
    assert why is None, why


def test_overshoot_slowed_by_drag_alone_fires():
    """At 100 % of ANGLE_MAX a waypoint passed downwind at 2.5 m/s is braked by drag alone (~0.1 m/s²): tens of
    metres before it would stop, so not a recovery."""
    why, at = _fly(_monitor(), 8.0, lambda t: 15.0, lambda t: -2.5 + 0.1 * t)
    assert why is not None and at < 3.2, (why, at)


def test_calm_air_does_not_fire():
    why, _ = _fly(_monitor(), 30.0, lambda t: 1.0, lambda t: 0.0)
    assert why is None, why


def test_new_leg_starts_the_watch_again():
    m = _monitor()
    why, _ = _fly(m, 2.5, lambda t: 15.0, lambda t: -0.4)
    assert why is None
    why, at = _fly(m, 10.0, lambda t: 15.0, lambda t: -0.4, t0_s=2.5, target=np.array([10.0, 10.0, -10.0]))
    assert why is not None and at >= 5.5, at  # the new leg's own 3 s


def test_telemetry_gap_starts_the_watch_again():
    m = _monitor()
    assert _fly(m, 2.5, lambda t: 15.0, lambda t: -0.4)[0] is None
    why, at = _fly(m, 10.0, lambda t: 15.0, lambda t: -0.4, t0_s=10.0)  # 7.5 s with no sample: nothing proven
    assert why is not None and at >= 13.0, at


def test_non_finite_sample_is_skipped():
    m = _monitor()
    assert m.update(0.0, math.nan, 0.0, np.zeros(3), np.zeros(3), TARGET) is None


def test_lean_and_angle_max_units():
    assert lean_rad(0.0, 0.0) == 0.0
    assert lean_rad(math.radians(15), 0.0) == pytest.approx(math.radians(15))
    assert lean_rad(math.radians(10), math.radians(10)) == pytest.approx(math.acos(math.cos(math.radians(10)) ** 2))
    assert angle_max_rad(1500) == pytest.approx(math.radians(15))
    with pytest.raises(ValueError, match="ANGLE_MAX 15 cdeg is outside ArduPilot's range 1000..8000 cdeg"):
        angle_max_rad(15)  # degrees given where ArduPilot has centidegrees


def test_bad_limits_are_refused():
    with pytest.raises(ValueError, match="lean_fraction"):
        AuthorityLimits(ANGLE_MAX, lean_fraction=1.5)
    with pytest.raises(ValueError, match="angle_max_rad"):
        AuthorityLimits(math.nan)
    with pytest.raises(ValueError, match="recover_s"):
        AuthorityLimits(ANGLE_MAX, recover_s=0.0)


def test_config_keys():
    cfg = validate({"flight": {"on_authority_lost": "rtl", "authority_window_s": 4.0}}, "c.yaml")
    assert cfg.flight["on_authority_lost"] == "rtl" and cfg.flight["authority_lean_fraction"] == 0.9
    assert validate({}).flight["on_authority_lost"] == "land"
    with pytest.raises(ConfigError, match="on_authority_lost"):
        validate({"flight": {"on_authority_lost": "loiter"}}, "c.yaml")
    with pytest.raises(ConfigError, match="authority_lean_fraction"):
        validate({"flight": {"authority_lean_fraction": 1.2}}, "c.yaml")


def test_overshoot_beside_the_target_that_brakes_does_not_fire():
    """Measured at 90 % of ANGLE_MAX (wind from the north): a leg west after a leg south overshoots south at
    2.5 m/s and brakes at ~0.25 m/s²; the closing speed falls (the target is now behind and beside), but the
    vehicle is recovering."""
    m = _monitor()
    target = np.array([0.0, 0.0, -10.0])
    n, e = 0.4, 10.0
    why = None
    for k in range(int(6.0 * RATE_HZ)):
        t = k / RATE_HZ
        vn, ve = -2.5 + 0.25 * t, -0.3
        n, e = n + vn / RATE_HZ, e + ve / RATE_HZ
        why = why or m.update(t, 0.0, math.radians(14.8), np.array([vn, ve, 0.0]), np.array([n, e, -10.0]), target)
    assert why is None, why


def test_steady_drift_beside_the_target_fires():
    """Beyond authority on a leg across the wind: drifting downwind at a steady 0.8 m/s while the target is
    east."""
    m = _monitor()
    target = np.array([0.0, 10.0, -10.0])
    n = 0.0
    why = None
    for k in range(int(6.0 * RATE_HZ)):
        t = k / RATE_HZ
        n -= 0.8 / RATE_HZ
        why = why or m.update(t, math.radians(15.0), 0.0, np.array([-0.8, 0.0, 0.0]), np.array([n, 0.0, -10.0]),
                              target)
    assert why is not None, "a steady drift beside the target"
