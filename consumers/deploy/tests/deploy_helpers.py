"""Shared by the mavdeploy tests: free localhost ports and a simulated vehicle with a link to it."""

from __future__ import annotations

import contextlib
import socket
import time

from mavdeploy import VehicleLink
from mavdeploy.sim import SimVehicle


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def sim_and_link(vehicle="copter", seed=0, record=None, **link_kw):
    """A real-time SimVehicle on udpin:127.0.0.1:PORT and a connected VehicleLink (udpout).
    ``record``: a list that receives (wall time, chan1..8) of every override the vehicle accepts."""
    port = free_port()
    sim = SimVehicle(vehicle, f"udpin:127.0.0.1:{port}", seed=seed)
    if record is not None:
        sim.on_override = lambda msg, t: record.append((t, [getattr(msg, f"chan{i}_raw") for i in range(1, 9)]))
    sim.start()
    link = VehicleLink(f"udpout:127.0.0.1:{port}", **link_kw)
    try:
        link.connect(timeout=5)
        yield sim, link
    finally:
        link.close()
        sim.close()


def wait_until(predicate, timeout=5.0, period=0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(period)
    return predicate()
