"""A real ground station, MAVProxy, against the simulated vehicle: as the GCS, then as a router.

MAVProxy is not a runtime dependency (its wheel pulls opencv-python, which clashes with our
opencv-python-headless); ``.ci/run`` installs it with ``--no-deps`` plus what it needs (README,
"mavdeploy"). Without it the test is skipped, except in CI (``CI=true``), where it fails.
"""

import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from deploy_helpers import free_port, wait_until

from mavdeploy import ChannelMap, Pilot, PilotConfig, VehicleLink
from mavdeploy.mavlink import mavutil
from mavdeploy.sim import SimVehicle

INSTALL = 'pip install --no-deps "MAVProxy==1.8.75" "pyserial==3.5" "defusedxml==0.7.1" "pynmeagps==1.1.8"'


def _mavproxy() -> str:
    exe = Path(sys.executable).with_name("mavproxy.py")
    found = str(exe) if exe.exists() else shutil.which("mavproxy.py")
    if found is None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"MAVProxy is not installed; CI must run this test ({INSTALL})")
        pytest.skip(f"MAVProxy is not installed ({INSTALL})")
    return found


class MavProxy:
    """mavproxy.py on a pipe: commands in, console lines out."""

    def __init__(self, exe, master, out, state_dir):
        self.proc = subprocess.Popen(
            [
                sys.executable,
                exe,
                f"--master={master}",
                f"--out={out}",
                "--state-basedir",
                str(state_dir),
                "--logfile",
                str(state_dir / "mavproxy.tlog"),
                "--default-modules",
                "mode,arm,rc,cmdlong,param",
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line)

    def expect(self, text, timeout=15.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"MAVProxy never printed {text!r}; last lines: {self.seen[-10:]}")

    def send(self, command):
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def stop(self):
        try:
            self.proc.stdin.close()  # EOF on its console ends MAVProxy
            self.proc.wait(timeout=10)
        except (subprocess.TimeoutExpired, OSError):
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.mark.slow  # separate processes
def test_mavproxy_as_gcs_and_as_router(tmp_path):
    exe = _mavproxy()
    vport, oport = free_port(), free_port()
    sim = SimVehicle("copter", f"udpin:127.0.0.1:{vport}").start()
    mp = MavProxy(exe, f"udpout:127.0.0.1:{vport}", f"udp:127.0.0.1:{oport}", tmp_path)
    try:
        # 1. MAVProxy is the GCS: heartbeat, mode, arm, overrides, motion read back
        mp.expect("online system 1")
        mp.send("mode LOITER")
        mp.expect("DO_SET_MODE: ACCEPTED")
        assert wait_until(lambda: sim.mode == "LOITER")
        mp.send("arm throttle")
        mp.expect("COMPONENT_ARM_DISARM: ACCEPTED")
        assert wait_until(lambda: sim.armed)
        mp.send("rc 3 1800")  # climb
        assert wait_until(lambda: sim.state.pos[2] < -1.0, timeout=10)
        mp.send("rc 3 1500")
        mp.send("rc 2 1300")  # pitch forward: north at yaw 0
        assert wait_until(lambda: sim.state.vel[0] > 1.0 and sim.state.pos[0] > 1.0, timeout=10)
        assert abs(sim.state.vel[1]) < 0.05
        mp.send("status LOCAL_POSITION_NED")
        line = mp.expect("LOCAL_POSITION_NED {")
        x = float(line.split("x : ")[1].split(",")[0])
        assert x > 0.5  # MAVProxy reads the motion back from the vehicle's telemetry
        mp.send("rc all 0")  # MAVProxy releases the sticks
        assert wait_until(lambda: all(sim._override[c] is None for c in range(4)))

        # 2. MAVProxy routes (as sim_vehicle.py does for SITL): the deploy link on its --out port
        with VehicleLink(f"udpin:127.0.0.1:{oport}").connect(timeout=10) as link:
            assert link.state.mode == "LOITER" and link.state.armed
            x0 = sim.state.pos[1]
            with Pilot(link, ChannelMap.copter(), PilotConfig(rate_hz=20)) as pilot:
                t_end = time.monotonic() + 2.5
                while time.monotonic() < t_end:
                    pilot.command([0.5, 0.0, 0.0, 0.0])  # right = east at yaw 0
                    time.sleep(0.1)
            assert sim.state.pos[1] - x0 > 0.5 and sim.state.vel[1] > 0.5
            link.set_mode("ALT_HOLD")
            assert sim.mode == "ALT_HOLD"
    finally:
        mp.stop()
        sim.close()
    assert mp.proc.returncode is not None
    log = mavutil.mavlink_connection(str(tmp_path / "mavproxy.tlog"))  # MAVProxy's own flight log
    kinds = set()
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "RC_CHANNELS_OVERRIDE"} <= kinds
