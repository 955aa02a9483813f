"""The closed-loop pattern of the benchmark: link + pilot over real UDP, the vehicle in lock-step on
the simulation clock, deterministic from the seed."""

import threading

import numpy as np
from deploy_helpers import free_port

from mavdeploy import ChannelMap, Pilot, PilotConfig, VehicleLink
from mavdeploy.sim import SimVehicle, load_params


def _episode(seed: int, steps: int = 60, dt: float = 0.05) -> np.ndarray:
    d = load_params("copter").model_dump()
    d["disturbance"]["gust_sigma"] = 0.3
    sim = SimVehicle(type(load_params("copter")).model_validate(d), f"udpin:127.0.0.1:{free_port()}", seed=seed)
    link = VehicleLink(sim.endpoint.replace("udpin", "udpout"))
    connecting = threading.Thread(target=link.connect, kwargs={"timeout": 5})
    connecting.start()
    try:
        assert sim.pump(lambda: sim.gcs_heartbeat_t is not None, timeout=5)
        sim.step(0.0)  # t = 0: the vehicle's first heartbeat
        connecting.join()
        sim.mode, sim.armed = "LOITER", True
        pilot = Pilot(link, ChannelMap.copter(), PilotConfig(rate_hz=20), clock=lambda: sim.time)
        out = []
        for k in range(steps):
            if k % 3 == 0:  # perception at a third of the override rate
                pilot.command([0.2 * np.sin(k / 9), 0.5, 0.6 if k < 30 else 0.0, 0.1])
            n = sim.overrides_received
            assert pilot.tick() is not None
            assert sim.pump(lambda n=n: sim.overrides_received > n, timeout=2)
            s = sim.step(dt)
            out.append(s.pos + s.vel + (s.roll, s.pitch, s.yaw))
        return np.array(out)
    finally:
        link.close()
        sim.close()


def test_closed_loop_over_udp_is_deterministic_from_the_seed():
    a, b, c = _episode(7), _episode(7), _episode(8)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()
    assert a[-1, 0] > 1.0 and a[-1, 2] < -0.5  # it flew forward and up
