"""The simulated vehicle in lock-step: ArduPilot's RC handling, Loiter / car dynamics, determinism."""

import math

import numpy as np
import pytest
from deploy_helpers import free_port

from mavdeploy.mavlink import mavutil
from mavdeploy.sim import ParamsError, SimVehicle, load_params
from mavdeploy.sim.dynamics import VehicleState, car_step, copter_step


class Gcs:
    """A bare pymavlink GCS that sends overrides to a lock-stepped SimVehicle and waits for them."""

    def __init__(self, sim, sysid=255):
        self.sim = sim
        self.conn = mavutil.mavlink_connection(f"udpout:{sim.endpoint.split(':', 1)[1]}", source_system=sysid)

    def override(self, *chans):
        n = self.sim.overrides_received
        fields = list(chans) + [65535] * (18 - len(chans))
        self.conn.mav.rc_channels_override_send(1, 1, *fields)
        self.sim.pump(lambda: self.sim.overrides_received > n, timeout=2)

    def close(self):
        self.conn.close()


def _flying_sim(params="copter", seed=0, mode="LOITER"):
    sim = SimVehicle(params, f"udpin:127.0.0.1:{free_port()}", seed=seed)
    sim.mode, sim.armed = mode, True
    sim.state = VehicleState(pos=(0.0, 0.0, -2.0), landed=False)
    return sim


def test_loiter_stick_gives_velocity_up_to_loit_speed_with_the_acceleration_limit():
    sim = _flying_sim()
    gcs = Gcs(sim)
    try:
        gcs.override(1500, 1100, 1500, 1500)  # full forward
        speeds = []
        for _ in range(60):  # 6 s, re-sent at 10 Hz so RC_OVERRIDE_TIME never lapses
            gcs.override(1500, 1100, 1500, 1500)
            s = sim.step(0.1)
            speeds.append(s.vel[0])
        p = sim.params.loiter
        assert speeds[-1] == pytest.approx(p.speed, rel=0.03)  # LOIT_SPEED, northwards (yaw 0)
        accel = np.diff([0.0] + speeds) / 0.1
        assert accel.max() <= p.accel_max * 1.05
        assert abs(sim.state.pos[1]) < 1e-6 and sim.state.pos[2] == pytest.approx(-2.0, abs=1e-6)
        assert sim.state.pitch < 0  # nose down going forward
    finally:
        gcs.close()
        sim.close()


def test_centred_sticks_brake_and_hold_position():
    sim = _flying_sim()
    sim.state = VehicleState(pos=(0.0, 0.0, -2.0), vel=(3.0, 0.0, 0.0), landed=False)
    try:
        for _ in range(100):
            sim.step(0.1)
        mid = sim.state.pos
        for _ in range(50):
            sim.step(0.1)
        assert sim.state.speed < 0.02 and math.dist(mid, sim.state.pos) < 0.02
    finally:
        sim.close()


def test_throttle_climbs_and_yaw_turns():
    sim = _flying_sim()
    gcs = Gcs(sim)
    try:
        for _ in range(30):
            gcs.override(1500, 1500, 1900, 1900)
            sim.step(0.1)
        p = sim.params.loiter
        assert -sim.state.vel[2] == pytest.approx(p.climb_up, rel=0.02)
        assert sim.state.yaw_rate == pytest.approx(math.radians(p.yaw_rate))
    finally:
        gcs.close()
        sim.close()


def test_override_timeout_release_and_unchanged():
    sim = _flying_sim()
    gcs = Gcs(sim)
    try:
        gcs.override(1700, 1300, 1500, 1500)
        assert sim.channel_pwm(1) == 1700 and sim.channel_pwm(2) == 1300
        gcs.override(65535, 0)  # channel 1 unchanged, channel 2 released
        assert sim.channel_pwm(1) == 1700 and sim.channel_pwm(2) == 1500
        sim.step(sim.params.rc.override_time + 0.1)  # RC_OVERRIDE_TIME lapses: back to trim
        assert sim.channel_pwm(1) == 1500
    finally:
        gcs.close()
        sim.close()


def test_overrides_from_a_gcs_other_than_sysid_mygcs_are_ignored():
    sim = _flying_sim()
    other = Gcs(sim, sysid=42)
    try:
        other.conn.mav.rc_channels_override_send(1, 1, 1900, *([65535] * 17))
        sim.pump(timeout=1)
        assert sim.overrides_received == 0 and sim.channel_pwm(1) == 1500
    finally:
        other.close()
        sim.close()


def test_deadzones_as_ardupilot():
    sim = _flying_sim()
    gcs = Gcs(sim)
    try:
        gcs.override(1515, 1500, 1590, 1500)  # inside RC1_DZ (20) and THR_DZ (100)
        assert sim.inputs() == (0.0, 0.0, 0.0, 0.0)
        gcs.override(1900, 1100, 1900, 1500)
        assert sim.inputs() == (1.0, -1.0, 1.0, 0.0)
    finally:
        gcs.close()
        sim.close()


def _with(params, section, **values):
    d = params.model_dump()
    d[section].update(values)
    return type(params).model_validate(d)


def _trajectory(seed):
    p = _with(load_params("copter"), "disturbance", gust_sigma=0.5)
    rng = np.random.default_rng(seed)
    s = VehicleState(pos=(0.0, 0.0, -2.0), landed=False)
    out = []
    for i in range(400):
        s = copter_step(s, (0.3, -0.5, 0.0, 0.2) if i < 200 else (0, 0, 0, 0), "LOITER", True, 0.005, p, rng)
        out.append(s.pos + s.vel + (s.roll, s.pitch, s.yaw))
    return np.array(out)


def test_lock_step_is_deterministic_from_the_seed():
    a, b, c = _trajectory(3), _trajectory(3), _trajectory(4)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_simulated_time_does_not_follow_the_wall_clock():
    sim = _flying_sim()
    try:
        sim.step(10.0)  # ten simulated seconds at once
        assert sim.time == pytest.approx(10.0)
    finally:
        sim.close()


def test_car_drives_straight_and_turns_with_diff_drive_saturation():
    p = load_params("car")
    rng = np.random.default_rng(0)
    s = VehicleState()
    for _ in range(400):  # 2 s full throttle
        s = car_step(s, (0.0, 0.0, 1.0, 0.0), "MANUAL", True, 0.005, p, rng)
    assert s.speed == pytest.approx(p.drive.cruise_speed, rel=0.01) and abs(s.pos[1]) < 1e-9
    s = VehicleState()
    for _ in range(400):  # full steering alone: turns on the spot to the right (clockwise)
        s = car_step(s, (1.0, 0.0, 0.0, 0.0), "MANUAL", True, 0.005, p, rng)
    assert s.yaw_rate == pytest.approx(math.radians(p.drive.turn_rate), rel=0.01)
    assert math.hypot(s.pos[0], s.pos[1]) < 1e-6
    p = _with(p, "drive", wheel_speed_max=1.03)
    s = VehicleState()
    for _ in range(400):  # both: the outer side saturates, the turn radius is kept
        s = car_step(s, (1.0, 0.0, 1.0, 0.0), "MANUAL", True, 0.005, p, rng)
    assert max(abs(w) for w in s.wheels) == pytest.approx(p.drive.wheel_speed_max, rel=0.01)
    assert s.speed / s.yaw_rate == pytest.approx(p.drive.cruise_speed / math.radians(p.drive.turn_rate), rel=0.01)
    for _ in range(400):
        s = car_step(s, (1.0, 0.0, 1.0, 0.0), "HOLD", True, 0.005, p, rng)
    assert s.speed < 1e-3


def test_bad_params_name_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[vehicle]\nkind = "copter"\n[loiter]\nspeed = -1.0\n')
    with pytest.raises(ParamsError, match=r"bad.toml: loiter.speed: Input should be greater than 0, got -1.0"):
        load_params(bad)
    bad.write_text('[vehicle]\nkind = "copter"\n[loiter]\nsped = 1.0\n')
    with pytest.raises(ParamsError, match=r"bad.toml: loiter.sped: Extra inputs are not permitted"):
        load_params(bad)
    with pytest.raises(ParamsError, match=r"missing.toml: cannot read"):
        load_params(tmp_path / "missing.toml")


def test_guided_ignores_the_sticks_and_holds():
    sim = _flying_sim(mode="GUIDED")
    gcs = Gcs(sim)
    try:
        for _ in range(20):
            gcs.override(1900, 1100, 1900, 1900)
            sim.step(0.1)
        assert sim.state.speed < 1e-9 and sim.state.pos == (0.0, 0.0, -2.0) and sim.state.yaw == 0.0
    finally:
        gcs.close()
        sim.close()
