"""Sticks -> PWM: limits, trims, reversal, deadband, speed cap, slew limit, release/unchanged."""

import numpy as np
import pytest

from mavdeploy import RELEASE, UNCHANGED, Channel, ChannelMap


def test_copter_map_follows_ardupilot_conventions():
    m = ChannelMap.copter(slew=None)
    assert m.target_pwm([0, 0, 0, 0]) == {1: 1500, 2: 1500, 3: 1500, 4: 1500}
    full = m.target_pwm([1, 1, 1, 1])
    assert full[1] == 1900 and full[3] == 1900 and full[4] == 1900
    assert full[2] == 1100  # forward is a low RC2 pulse (nose down)
    assert m.target_pwm([0, 0, -1, 0])[3] == 1100
    # half stick past the flight controller's 20 us deadzone: 1500 - (20 + 0.5 * 380)
    assert m.target_pwm([-0.5, 0, 0, 0])[1] == 1290
    assert m.target_pwm([0, 0, 0.5, 0])[3] == 1500 + 100 + 0.5 * 300  # THR_DZ 100 us


def test_the_simulator_decodes_exactly_what_the_map_encodes():
    from deploy_helpers import free_port

    from mavdeploy.sim import SimVehicle

    m = ChannelMap.copter(slew=None)
    with SimVehicle("copter", f"udpin:127.0.0.1:{free_port()}") as sim:
        for sticks in ([0.3, -0.7, 0.25, 0.9], [-1, 1, -1, -1], [0.05, 0.0, -0.1, 0.0]):
            pwm = m.target_pwm(sticks)
            sim._override = [(int(round(pwm[c])), 0.0) for c in (1, 2, 3, 4)] + [None] * 14
            roll, pitch, thr, yaw = sim.inputs()
            # within one PWM step; RC2 is reversed: forward stick = nose down = negative pitch input
            assert (roll, -pitch, thr, yaw) == pytest.approx(sticks, abs=1 / 300)


def test_asymmetric_limits_trim_and_deadband():
    c = Channel(5, min=1000, trim=1400, max=2000, deadband=0.1)
    assert c.pwm(0.05) == 1400 and c.pwm(-0.05) == 1400  # inside the deadband
    assert c.pwm(0.5) == 1700 and c.pwm(-0.5) == 1200  # each side scaled to its own span
    assert c.pwm(3.0) == 2000 and c.pwm(-3.0) == 1000  # clipped to the PWM limits


def test_speed_cap_bounds_the_horizontal_stick_norm():
    m = ChannelMap.copter(max_speed=1.0, full_stick_speed=4.0, slew=None)
    s = m.capped(np.array([1.0, 1.0, 1.0, 1.0]))
    assert np.hypot(s[0], s[1]) == pytest.approx(0.25)
    assert s[2] == 1.0 and s[3] == 1.0  # throttle and yaw untouched
    assert m.capped(np.array([0.1, 0.1, 0, 0]))[0] == pytest.approx(0.1)  # below the cap: unchanged
    rover = ChannelMap.rover(max_speed=0.5, full_stick_speed=1.0)
    assert rover.capped(np.array([0, 0, 1.0, 1.0]))[2] == pytest.approx(0.5)


def test_slew_limit_in_pwm_per_second():
    m = ChannelMap.copter(slew=1000.0)
    prev = m.neutral()
    out = m.slewed(m.target_pwm([1, 0, 0, 0]), prev, 0.05)
    assert out[1] == pytest.approx(1550.0)  # 1000 us/s * 0.05 s
    assert m.slewed(m.target_pwm([1, 0, 0, 0]), None, 0.05)[1] == 1900  # no history: no limit


def test_fields_release_and_unchanged():
    m = ChannelMap.copter()
    f = m.fields(m.neutral())
    assert len(f) == 18 and f[:4] == [1500] * 4 and f[4:] == [UNCHANGED] * 14
    r = m.fields(None)
    assert r[:4] == [RELEASE] * 4 and r[4:] == [UNCHANGED] * 14
    rover = ChannelMap.rover().fields(None)
    assert rover[0] == RELEASE and rover[2] == RELEASE and rover[1] == UNCHANGED and rover[3] == UNCHANGED


def test_bad_maps_are_rejected_with_the_field():
    with pytest.raises(ValueError, match="channel 3: need 800 <= min < trim < max"):
        Channel(3, min=1600, trim=1500)
    with pytest.raises(ValueError, match="two axes on one RC channel"):
        ChannelMap({"roll": Channel(1), "yaw": Channel(1)})
    with pytest.raises(ValueError, match="unknown axes"):
        ChannelMap({"gimbal": Channel(6)})
    with pytest.raises(ValueError, match="sticks: expected 4 values"):
        ChannelMap.copter().target_pwm([0, 0, 0])
