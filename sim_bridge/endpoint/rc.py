"""RC input as ArduCopter 4.6 sees it: a receiver plus a ground station's RC_CHANNELS_OVERRIDE.

The simulated receiver is what ArduPilot SITL starts with: an idle transmitter, roll, pitch and yaw centred
(1500 µs), throttle and the switch channels low (1000 µs), 16 channels. A GCS overrides channels with
RC_CHANNELS_OVERRIDE (accepted only from SYSID_MYGCS, as GCS_MAVLINK::handle_rc_channels_override does);
an override lasts RC_OVERRIDE_TIME seconds after its last message (-1 for ever, 0 disables overrides), then
the receiver's value is back. The throttle stick maps to a climb rate as Copter::get_pilot_desired_climb_rate
does, so the throttle-following modes (LOITER, POSHOLD) descend with the stick low, as on SITL.
"""

from __future__ import annotations

RC_CHANNELS = 16  # SITL's SIM_RC_CHANCOUNT
MAVLINK_CHANNELS = 18  # RC_CHANNELS / RC_CHANNELS_OVERRIDE carry chan1..chan18
THROTTLE_CHANNEL = 3  # RCMAP_THROTTLE's default
# SITL's idle transmitter: sticks centred, throttle (channel 3) and the switches low
IDLE_RECEIVER_PWM = tuple(1500 if ch in (1, 2, 4) else 1000 for ch in range(1, RC_CHANNELS + 1))
UINT16_MAX = 0xFFFF
THROTTLE_INPUT_MAX = 1000  # the throttle channel's control_in range is 0..1000
RC_OPTIONS_ARMING_CHECK_THROTTLE = 32  # RC_OPTIONS bit 5, on by default


def throttle_control_in(pwm: int, rc_min: int, rc_max: int, dead_zone: int) -> int:
    """RC_Channel::pwm_to_range_dz for the throttle: 0 at or below RC3_MIN + RC3_DZ, 1000 at RC3_MAX (integer
    arithmetic as ArduPilot's)."""
    low = rc_min + dead_zone
    r_in = min(max(int(pwm), rc_min), rc_max)
    if r_in <= low or rc_max <= low:
        return 0
    return THROTTLE_INPUT_MAX * (r_in - low) // (rc_max - low)


def throttle_mid(rc_min: int, rc_max: int, dead_zone: int) -> int:
    """RC_Channel::get_control_mid for the throttle: control_in at the middle of RC3_MIN..RC3_MAX."""
    return throttle_control_in((rc_min + rc_max) // 2, rc_min, rc_max, dead_zone)


def pilot_climb_rate_cms(control_in: int, mid: int, thr_dz: int, speed_up_cms: float, speed_dn_cms: float) -> float:
    """Copter::get_pilot_desired_climb_rate (cm/s, up positive): zero within mid ± THR_DZ, PILOT_SPEED_UP at
    full stick, -PILOT_SPEED_DN (PILOT_SPEED_UP when 0) at the bottom."""
    dn = abs(speed_dn_cms) if speed_dn_cms else abs(speed_up_cms)
    dz = min(max(int(thr_dz), 0), 400)
    c = min(max(control_in, 0), THROTTLE_INPUT_MAX)
    top, bottom = mid + dz, mid - dz
    if c < bottom:
        return dn * (c - bottom) / bottom
    if c > top:
        return speed_up_cms * (c - top) / (THROTTLE_INPUT_MAX - top) if top < THROTTLE_INPUT_MAX else 0.0
    return 0.0


class RcInput:
    """Per-channel overrides over the idle receiver (ArduPilot's RC_Channel override_value / last_override_time).

    Times are the autopilot's clock (s)."""

    def __init__(self) -> None:
        self._override: dict[int, tuple[int, float]] = {}  # channel (1-based) -> (µs, time set)

    def override(self, values: list[int], now_s: float) -> None:
        """One RC_CHANNELS_OVERRIDE: chan1..8 UINT16_MAX = leave as is, 0 = release; chan9..18 0 or UINT16_MAX =
        leave as is, UINT16_MAX - 1 = release (the MAVLink spec, as ArduPilot reads it)."""
        for i, raw in enumerate(values[:MAVLINK_CHANNELS]):
            ch = i + 1
            if ch > RC_CHANNELS:
                break
            if raw == UINT16_MAX or (ch > 8 and raw == 0):
                continue
            value = 0 if (ch > 8 and raw == UINT16_MAX - 1) else int(raw)
            self._override[ch] = (value, now_s)

    def pwm(self, channel: int, now_s: float, override_time_s: float) -> int:
        """The channel's input (µs): a live override, else the receiver's."""
        value, at = self._override.get(channel, (0, 0.0))
        live = value > 0 and override_time_s != 0 and (override_time_s < 0 or now_s - at < override_time_s)
        return value if live else IDLE_RECEIVER_PWM[channel - 1]

    def channels(self, now_s: float, override_time_s: float) -> list[int]:
        """chan1..chan18 as RC_CHANNELS reports them (0 beyond the receiver's channels)."""
        values = [self.pwm(ch, now_s, override_time_s) for ch in range(1, RC_CHANNELS + 1)]
        return values + [0] * (MAVLINK_CHANNELS - RC_CHANNELS)
