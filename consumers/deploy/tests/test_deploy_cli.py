"""The mavdeploy command: a simulated vehicle process and the deploy link process, over UDP."""

import json
import subprocess
import sys

import pytest
from deploy_helpers import free_port

CLI = [sys.executable, "-m", "mavdeploy.cli"]


def _run(*args, timeout=60):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow  # separate processes
def test_sim_process_and_fly_process():
    port = free_port()
    sim = subprocess.Popen([*CLI, "sim", "--listen", f"udpin:127.0.0.1:{port}"], stderr=subprocess.PIPE, text=True)
    try:
        assert "mavdeploy sim: copter (sysid 1) on" in sim.stderr.readline()
        st = _run("status", f"udpout:127.0.0.1:{port}")
        assert st.returncode == 0, st.stderr
        assert json.loads(st.stdout)["mode"] == "STABILIZE"
        fly = _run(
            "fly",
            f"udpout:127.0.0.1:{port}",
            "--mode",
            "LOITER",
            "--arm",
            "--sticks",
            "0,0.5,0.5,0",
            "--duration",
            "2",
            "--max-speed",
            "1.0",
        )
        assert fly.returncode == 0, fly.stderr
        out = json.loads(fly.stdout)
        assert out["mode"] == "LOITER" and out["armed"]
        assert out["position"][0] > 0.3 and out["position"][2] < -0.3  # went forward (north) and up
        assert out["overrides_sent"] >= 30 and out["events"][0] == "active"
        assert abs(out["velocity"][0]) <= 1.05  # --max-speed against the vehicle's LOIT_SPEED
    finally:
        sim.terminate()
        sim.wait(timeout=10)


@pytest.mark.slow  # separate processes
def test_errors_are_one_line(tmp_path):
    port = free_port()
    r = _run("status", f"udpout:127.0.0.1:{port}", "--timeout", "0.5")
    assert r.returncode == 1
    assert r.stderr.strip() == f"mavdeploy: udpout:127.0.0.1:{port}: no HEARTBEAT from a vehicle within 0.5 s"
    bad = tmp_path / "p.toml"
    bad.write_text('[vehicle]\nkind = "plane"\n')
    r = _run("sim", "--params", str(bad), "--listen", f"udpin:127.0.0.1:{port}")
    assert r.returncode == 1 and r.stderr.count("\n") == 1
    assert r.stderr.startswith(f"mavdeploy: {bad}: vehicle.kind: Input should be 'copter' or 'car'")
    r = _run("fly", "udpout:127.0.0.1:1", "--sticks", "2,0,0,0")
    assert r.returncode == 2 and "each in [-1, 1]" in r.stderr
