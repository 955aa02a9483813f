"""VehicleLink against the simulated vehicle over real UDP / TCP sockets on 127.0.0.1 (no mocks)."""

import subprocess
import sys
import time
from pathlib import Path

import pytest
from deploy_helpers import free_port, sim_and_link, wait_until

from mavdeploy import CommandFailed, LinkError, VehicleLink
from mavdeploy.mavlink import mavutil
from mavdeploy.sim import SimVehicle


def test_heartbeat_mode_arm_and_telemetry_over_udp():
    with sim_and_link() as (sim, link):
        t0, n0, hb0 = time.monotonic(), sim.gcs_heartbeats, link.state.heartbeat_at
        assert link.target_system == 1 and link.mav_type == 2 and link.state.mode == "STABILIZE"
        assert n0 >= 1  # our heartbeat reached the vehicle
        link.set_mode("LOITER")
        assert sim.mode == "LOITER" and link.state.mode == "LOITER"
        link.arm()
        assert sim.armed and link.state.armed
        assert wait_until(lambda: link.state.position_at and link.state.attitude_at and link.state.status_at)
        assert link.state.battery_voltage == pytest.approx(12.6)
        assert link.read_param("LOIT_SPEED") == pytest.approx(sim.params.loiter.speed * 100)
        link.disarm()
        assert not sim.armed and not link.state.armed
        elapsed = time.monotonic() - t0
        assert abs((sim.gcs_heartbeats - n0) - elapsed) <= 1.5  # ours: 1 Hz
        assert link.state.heartbeat_at > hb0 + 1.5  # the vehicle's keep coming


def test_overrides_from_another_gcs_sysid_are_ignored_as_by_ardupilot():
    with sim_and_link(source_system=42) as (sim, link):
        link.send_override([1900] * 4 + [65535] * 14)
        time.sleep(0.3)
        assert sim.overrides_received == 0 and sim.channel_pwm(1) == 1500  # SYSID_MYGCS is 255


def test_rejections_are_clear_failures():
    with sim_and_link() as (sim, link):
        with pytest.raises(
            CommandFailed,
            match=r"udpout:127.0.0.1:\d+: mode RTL rejected by the vehicle: "
            r"MAV_RESULT_UNSUPPORTED",
        ):
            link.set_mode("RTL")  # an ArduCopter mode the simulator does not fly
        with pytest.raises(ValueError, match="mode 'HOVER': not a mode of this vehicle"):
            link.set_mode("HOVER")
        link.set_mode("LAND")
        with pytest.raises(CommandFailed, match="arm rejected by the vehicle: MAV_RESULT_FAILED"):
            link.arm()


def test_unconfirmed_command_times_out():
    with sim_and_link() as (sim, link):
        sim.stop()  # the vehicle stops answering (socket still open)
        with pytest.raises(CommandFailed, match=r"arm not confirmed by COMMAND_ACK and HEARTBEAT within 0.5 s"):
            link.arm(timeout=0.5)


def test_no_heartbeat_names_the_endpoint():
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(LinkError, match=rf"^udpout:127.0.0.1:{port}: no HEARTBEAT from a vehicle within 0.5 s$"):
        VehicleLink(f"udpout:127.0.0.1:{port}").connect(timeout=0.5)
    assert time.monotonic() - t0 < 3
    with pytest.raises(LinkError, match=r"^/nonexistent/ttyACM9: cannot open"):
        VehicleLink("/nonexistent/ttyACM9", baud=57600).connect(timeout=0.5)


def test_rover_modes_and_tcp_endpoint():
    port = free_port(kind=__import__("socket").SOCK_STREAM)
    sim = SimVehicle("car", f"tcpin:127.0.0.1:{port}").start()
    try:
        with VehicleLink(f"tcp:127.0.0.1:{port}").connect(timeout=5) as link:
            assert link.mav_type == 10 and link.state.mode == "MANUAL"
            link.set_mode("HOLD")
            assert sim.mode == "HOLD"
            link.arm()
            assert sim.armed
    finally:
        sim.close()


def test_flight_is_recorded_as_a_tlog_mavlogdump_reads(tmp_path):
    tlog = tmp_path / "flight.tlog"
    with sim_and_link(tlog=str(tlog)) as (sim, link):
        link.set_mode("LOITER")
        link.arm()
        link.send_override([1500, 1400, 1600, 1500] + [65535] * 14)
        assert wait_until(lambda: sim.overrides_received == 1)
        time.sleep(0.3)
        assert not tlog.exists() and tlog.with_name("flight.tlog.part").exists()  # in flight: .part
    assert tlog.exists() and not tlog.with_name("flight.tlog.part").exists()
    log = mavutil.mavlink_connection(str(tlog))
    kinds, sent = set(), None
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
        if m.get_type() == "RC_CHANNELS_OVERRIDE":
            sent = m
    assert {
        "HEARTBEAT",
        "ATTITUDE",
        "LOCAL_POSITION_NED",
        "SYS_STATUS",
        "COMMAND_LONG",
        "COMMAND_ACK",
        "RC_CHANNELS_OVERRIDE",
    } <= kinds  # both directions
    assert (sent.chan1_raw, sent.chan2_raw, sent.chan3_raw) == (1500, 1400, 1600)
    dump = Path(sys.executable).with_name("mavlogdump.py")
    out = subprocess.run(
        [sys.executable, str(dump), "--types", "RC_CHANNELS_OVERRIDE", str(tlog)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0 and "chan2_raw : 1400" in out.stdout
