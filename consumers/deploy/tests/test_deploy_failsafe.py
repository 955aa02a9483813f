"""Every fail-safe of the override loop, against the simulated vehicle over UDP on 127.0.0.1."""

import os
import signal
import subprocess
import sys
import time

import pytest
from deploy_helpers import free_port, sim_and_link, wait_until

from mavdeploy import ChannelMap, Pilot, PilotConfig
from mavdeploy.sim import SimVehicle

FORWARD = [0.0, 0.6, 0.0, 0.0]


def _take_off(link, sim):
    link.set_mode("LOITER")
    link.arm()
    link.send_override([1500, 1500, 1900, 1500] + [65535] * 14)
    assert wait_until(lambda: sim.state.pos[2] < -0.3)
    link.send_override([1500, 1500, 1500, 1500] + [65535] * 14)


def test_perception_timeout_goes_neutral_loiter_holds_then_release():
    record = []
    with sim_and_link(record=record) as (sim, link):
        _take_off(link, sim)
        cfg = PilotConfig(rate_hz=20, perception_timeout=0.4, release_after=0.6)
        with Pilot(link, ChannelMap.copter(), cfg) as pilot:
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                pilot.command(FORWARD)
                time.sleep(0.1)
            moving = sim.state.speed
            t_stop = time.perf_counter()  # the policy stops producing outputs
            assert wait_until(lambda: pilot.mode == "released", timeout=3)
            time.sleep(0.3)
            after = [r for r in record if r[0] > t_stop]
            n_at_release = len(record)
            time.sleep(0.5)
            assert len(record) == n_at_release  # silent after the three releases
        kinds = [e.kind for e in pilot.events]
        assert kinds[:3] == ["active", "neutral", "released"]
        neutral = [ch for t, ch in after if ch[:4] == [1500] * 4]
        released = [ch for t, ch in after if ch[:4] == [0] * 4]
        assert neutral and len(released) == 3
        first_neutral = next(t for t, ch in after if ch[:4] == [1500] * 4)
        assert 0.25 < first_neutral - t_stop < 1.0  # not before the 0.4 s timeout (less the last 0.1 s sleep)
        assert moving > 1.0
        assert wait_until(lambda: sim.state.speed < 0.05, timeout=5)  # Loiter brakes and holds
        held = sim.state.pos
        time.sleep(0.5)
        assert abs(sim.state.pos[0] - held[0]) < 0.05 and sim.state.pos[2] < -0.3  # still in the air


def test_link_loss_stops_sending_reports_and_recovers():
    with sim_and_link() as (sim, link):
        _take_off(link, sim)
        cfg = PilotConfig(rate_hz=20, link_timeout=1.0, perception_timeout=5.0)
        pilot = Pilot(link, ChannelMap.copter(), cfg).start()
        try:
            pilot.command(FORWARD)
            sim.stop()  # the vehicle falls silent: no heartbeats
            assert wait_until(lambda: pilot.mode == "link_lost", timeout=4)
            event = [e for e in pilot.events if e.kind == "link_lost"][0]
            assert "no HEARTBEAT for" in event.detail and link.connection in event.detail
            sent = pilot.sent
            time.sleep(0.5)
            assert pilot.sent == sent  # nothing sent while the link is down
            n = sim.overrides_received
            sim.pump(timeout=0.3)  # what reached the socket: only what was sent before the loss
            pilot.command(FORWARD)
            sim.start()
            assert wait_until(lambda: pilot.mode == "active", timeout=4)
            assert "link_restored" in [e.kind for e in pilot.events]
            assert wait_until(lambda: sim.overrides_received > n + 5)
        finally:
            pilot.stop()


@pytest.mark.parametrize("error, disarm", [(RuntimeError("policy crashed"), False), (KeyboardInterrupt(), True)])
def test_exception_or_ctrl_c_in_the_policy_neutral_release_and_disarm_if_configured(error, disarm):
    record = []
    with sim_and_link(record=record) as (sim, link):
        link.set_mode("LOITER")
        link.arm()  # on the ground, so a disarm is allowed
        cfg = PilotConfig(rate_hz=20, abort_hold=0.2, disarm_on_abort=disarm)
        with pytest.raises(type(error)):
            with Pilot(link, ChannelMap.copter(), cfg) as pilot:
                pilot.command([0.5, 0.5, 0.0, 0.0])
                time.sleep(0.3)
                t_error = time.perf_counter()
                raise error
        assert pilot.events[-1 if not disarm else -2].kind == "aborted"
        assert wait_until(lambda: all(sim._override[c] is None for c in range(4)))  # released

        def received():
            return [ch[:4] for t, ch in record if t > t_error]

        wait_until(lambda: received()[-3:] == [[0] * 4] * 3)  # the sim thread may not have logged all three yet
        after = received()
        first = after.index([1500] * 4)  # (a tick already on its way may land before)
        assert all(ch in ([1500] * 4, [0] * 4) for ch in after[first:])  # neutral ...
        assert after[-3:] == [[0] * 4] * 3  # ... then released
        assert sim.armed is (not disarm)
        assert link.state.armed is (not disarm)


def test_hard_speed_cap_in_flight():
    with sim_and_link() as (sim, link):
        _take_off(link, sim)
        cmap = ChannelMap.copter(max_speed=1.0, full_stick_speed=link.read_param("LOIT_SPEED") / 100)
        with Pilot(link, cmap, PilotConfig(rate_hz=25)) as pilot:
            peak, t_end = 0.0, time.monotonic() + 3.0
            while time.monotonic() < t_end:
                pilot.command([1.0, 1.0, 0.0, 0.0])  # full stick forward and right
                peak = max(peak, sim.state.speed)
                time.sleep(0.05)
        assert 0.9 < peak <= 1.0 + 0.02


@pytest.mark.slow  # separate processes
def test_ctrl_c_to_the_fly_command(tmp_path):
    port = free_port()
    record = []
    sim = SimVehicle("copter", f"udpin:127.0.0.1:{port}")
    sim.on_override = lambda msg, t: record.append([getattr(msg, f"chan{i}_raw") for i in range(1, 5)])
    sim.start()
    try:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "mavdeploy.cli",
                "fly",
                f"udpout:127.0.0.1:{port}",
                "--mode",
                "LOITER",
                "--arm",
                "--disarm-on-abort",
                "--sticks",
                "0,0.5,0,0",
                "--duration",
                "60",
                "--tlog",
                str(tmp_path / "f.tlog"),
            ],
            env=env,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert wait_until(lambda: sim.armed and len(record) > 5, timeout=20)
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 130 and "aborted (Ctrl-C)" in err
        assert record[-1] == [0, 0, 0, 0] and [1500] * 4 in record
        assert not sim.armed
        assert (tmp_path / "f.tlog").stat().st_size > 0
    finally:
        sim.close()
