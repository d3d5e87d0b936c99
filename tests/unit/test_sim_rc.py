"""sim-bridge's RC input (sim_bridge/endpoint/rc.py) and what the vehicle does with it, without sockets: the
throttle stick's climb rate as Copter::get_pilot_desired_climb_rate computes it, RC_CHANNELS_OVERRIDE's field
rules and timeout, LOITER/POSHOLD following the stick, and the arming throttle checks."""

from __future__ import annotations

import pytest

from sim_bridge.endpoint.rc import (
    IDLE_RECEIVER_PWM,
    UINT16_MAX,
    RcInput,
    pilot_climb_rate_cms,
    throttle_control_in,
    throttle_mid,
)
from sim_bridge.endpoint.vehicle import ACCEPTED, FAILED, Mode
from tests.unit.test_sim_bridge_endpoint import _hovering, _run, _vehicle

MIN, MAX, DZ, THR_DZ = 1000, 2000, 30, 100  # ArduCopter's defaults (reference session)


def climb_cms(pwm: int, up: float = 250.0, dn: float = 0.0) -> float:
    return pilot_climb_rate_cms(throttle_control_in(pwm, MIN, MAX, DZ), throttle_mid(MIN, MAX, DZ), THR_DZ, up, dn)


def test_throttle_stick_maps_to_climb_rate_as_arducopter() -> None:
    assert throttle_control_in(1000, MIN, MAX, DZ) == 0 and throttle_control_in(1030, MIN, MAX, DZ) == 0
    assert throttle_control_in(2000, MIN, MAX, DZ) == 1000 and throttle_control_in(2100, MIN, MAX, DZ) == 1000
    assert throttle_mid(MIN, MAX, DZ) == 484  # (1500 - 1030) * 1000 // 970
    assert climb_cms(1000) == -250.0  # stick low: PILOT_SPEED_DN 0 means PILOT_SPEED_UP
    assert climb_cms(1000, dn=150.0) == -150.0
    assert climb_cms(2000) == 250.0
    for pwm in (1403, 1500, 1596):  # mid ± THR_DZ: hold
        assert climb_cms(pwm) == 0.0, pwm
    assert climb_cms(1402) < 0 < climb_cms(1598)


def test_override_fields_release_and_timeout() -> None:
    rc = RcInput()
    assert rc.channels(0.0, 3.0)[:4] == [1500, 1500, 1000, 1500] and rc.channels(0.0, 3.0)[16:] == [0, 0]
    rc.override([UINT16_MAX, UINT16_MAX, 1500] + [UINT16_MAX] * 15, now_s=10.0)
    assert rc.pwm(3, 12.9, 3.0) == 1500 and rc.pwm(1, 12.9, 3.0) == IDLE_RECEIVER_PWM[0]
    assert rc.pwm(3, 13.0, 3.0) == 1000  # RC_OVERRIDE_TIME after the last message: the receiver again
    assert rc.pwm(3, 1e6, -1.0) == 1500  # -1: never times out
    assert rc.pwm(3, 10.0, 0.0) == 1000  # 0: overrides disabled
    rc.override([UINT16_MAX, UINT16_MAX, 0] + [UINT16_MAX] * 15, now_s=11.0)  # chan1..8: 0 releases
    assert rc.pwm(3, 11.0, -1.0) == 1000
    rc.override([0] * 8 + [1700, 0] + [UINT16_MAX] * 8, now_s=12.0)  # chan9..18: 0 leaves the channel as is
    assert rc.pwm(9, 12.0, 3.0) == 1700 and rc.pwm(10, 12.0, 3.0) == 1000
    rc.override([0] * 8 + [UINT16_MAX - 1] + [0] * 9, now_s=12.5)  # UINT16_MAX - 1 releases chan9..18
    assert rc.pwm(9, 12.5, 3.0) == 1000


def _loiter_for(v, seconds: float, throttle_pwm: int | None) -> list[float]:
    """Altitudes above home every 0.5 s in LOITER, the throttle overridden (resent like a GCS) or not."""
    alts = []
    for _ in range(int(seconds / 0.5)):
        if throttle_pwm is not None:
            v.rc_override([UINT16_MAX, UINT16_MAX, throttle_pwm] + [UINT16_MAX] * 15)
        _run(v, 0.5)
        alts.append(v.altitude_above_home_m())
    return alts


@pytest.mark.parametrize("mode", [Mode.LOITER, Mode.POSHOLD])
def test_throttle_following_modes_descend_with_the_stick_low_and_land(mode) -> None:
    v, rec = _hovering()
    assert v.set_mode(mode)
    peak_mps = 0.0
    for _ in range(60):
        _run(v, 0.2)
        peak_mps = max(peak_mps, float(v.velocity_ned_mps[2]))
        if v.landed:
            break
    assert v.landed, f"{mode.name} with the throttle low did not come down: {v.altitude_above_home_m():.1f} m"
    assert peak_mps == pytest.approx(2.5, abs=0.2)  # PILOT_SPEED_DN (0 = PILOT_SPEED_UP 250 cm/s), no slow-down
    _run(v, v.params.get("DISARM_DELAY") + 0.5)
    assert not v.armed and rec.texts[-1] == (6, "Disarming motors")


def test_loiter_holds_with_the_stick_mid_and_climbs_with_it_high() -> None:
    v, _ = _hovering()
    assert v.set_mode(Mode.LOITER)
    start = v.altitude_above_home_m()
    held = _loiter_for(v, 6.0, 1500)
    assert max(abs(a - start) for a in held) < 0.2, held
    climbed = _loiter_for(v, 3.0, 2000)
    assert climbed[-1] > start + 4.0  # 2.5 m/s at full stick
    # the override stops: after RC_OVERRIDE_TIME the idle receiver's low throttle is back, and it descends
    after = _loiter_for(v, 10.0, None)
    assert after[4] > after[0] and max(after) - after[-1] > 2.0, after  # climbs on for 3 s, then comes down
    assert v.velocity_ned_mps[2] == pytest.approx(2.5, abs=0.2)


def test_guided_and_brake_hold_altitude_with_the_stick_low() -> None:
    v, _ = _hovering()
    for mode in (Mode.GUIDED, Mode.BRAKE):
        assert v.set_mode(mode)
        start = v.altitude_above_home_m()
        _run(v, 5.0)
        assert abs(v.altitude_above_home_m() - start) < 0.2, mode


def test_arming_throttle_checks() -> None:
    """AP_Arming_Copter::arm_checks ("Throttle too high", not for a GCS arming GUIDED/AUTO) then
    AP_Arming::rc_arm_checks ("Throttle (RC3) is not neutral": any throttle above zero, RC_OPTIONS bit 5)."""
    v, rec = _vehicle()
    _run(v, 0.3)

    def arm_with(pwm: int, mode: Mode) -> tuple[int, str]:
        v.rc_override([UINT16_MAX, UINT16_MAX, pwm] + [UINT16_MAX] * 15)
        assert v.set_mode(mode)
        return v.arm(force=False), rec.texts[-1][1]

    assert arm_with(1500, Mode.GUIDED) == (FAILED, "Arm: Throttle (RC3) is not neutral")
    assert arm_with(1700, Mode.GUIDED) == (FAILED, "Arm: Throttle (RC3) is not neutral")
    assert arm_with(1700, Mode.LOITER) == (FAILED, "Arm: Throttle too high")
    assert arm_with(1500, Mode.LOITER) == (FAILED, "Arm: Throttle (RC3) is not neutral")
    assert arm_with(1200, Mode.STABILIZE) == (FAILED, "Arm: Throttle too high")  # manual throttle: must be 0
    v.params.set("RC_OPTIONS", 0)
    assert arm_with(1500, Mode.GUIDED)[0] == ACCEPTED  # without ARMING_CHECK_THROTTLE a GCS may arm GUIDED
    assert v.disarm(force=False) == ACCEPTED
    v.params.set("RC_OPTIONS", 32)
    assert arm_with(1030, Mode.GUIDED)[0] == ACCEPTED  # within RC3_DZ of RC3_MIN: zero
    assert v.disarm(force=False) == ACCEPTED
    assert arm_with(1500, Mode.GUIDED)[0] == FAILED
    assert v.arm(force=True) == ACCEPTED  # forced (2989): the checks are skipped


def test_auto_disarm_waits_for_the_throttle_at_zero() -> None:
    """Copter::auto_disarm_check resets its timer while the throttle is above zero (not ap.throttle_zero)."""
    v, _ = _vehicle()
    _run(v, 0.3)
    assert v.set_mode(Mode.GUIDED) and v.arm(force=False) == ACCEPTED
    delay = v.params.get("DISARM_DELAY")
    for _ in range(int(delay + 3)):
        v.rc_override([UINT16_MAX, UINT16_MAX, 1500] + [UINT16_MAX] * 15)
        _run(v, 1.0)
    assert v.armed
    _run(v, delay + 4.0)  # the override timed out: the idle throttle is at zero
    assert not v.armed
