"""The ``mavdeploy`` command: ``sim`` (a simulated vehicle), ``status`` and ``fly`` (the deploy link).

``fly`` exercises the whole deploy path with constant sticks: connect, mode, arm, overrides at
``--rate`` from a "policy" that outputs ``--sticks`` at 8 Hz (the thesis's perception rate), with every
fail-safe of ``Pilot`` in force. Errors print one line and exit 1; Ctrl-C exits 130 after the abort
sequence (neutral, release, disarm if ``--disarm-on-abort``).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

from .channels import ChannelMap
from .link import LinkError, VehicleLink
from .pilot import Pilot, PilotConfig
from .sim.params import ParamsError

PERCEPTION_HZ = 8.0


def _sticks(text: str):
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 4 comma-separated numbers, got {text!r}") from None
    if len(vals) != 4 or any(not -1 <= v <= 1 for v in vals):
        raise argparse.ArgumentTypeError(f"expected roll,pitch,throttle,yaw each in [-1, 1], got {text!r}")
    return vals


def _link_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "connection",
        help="pymavlink connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
        "or a serial device such as /dev/ttyACM0",
    )
    p.add_argument("--baud", type=int, default=115200, help="serial baud rate")
    p.add_argument(
        "--gcs-sysid",
        type=int,
        default=255,
        help="our MAVLink system id; ArduPilot takes RC overrides only from SYSID_MYGCS (default 255)",
    )
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle's heartbeat")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mavdeploy", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sim", help="run a simulated ArduCopter / ArduRover in real time")
    s.add_argument("--vehicle", choices=("copter", "car"), default="copter")
    s.add_argument("--params", help="parameter TOML file (default: the shipped one for --vehicle)")
    s.add_argument("--listen", default="udpin:127.0.0.1:14550", help="MAVLink endpoint (pymavlink syntax)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--sysid", type=int, default=1)

    st = sub.add_parser("status", help="connect, print the vehicle's state as JSON, disconnect")
    _link_args(st)

    f = sub.add_parser("fly", help="fly constant sticks through the deploy link, with all fail-safes")
    _link_args(f)
    f.add_argument("--vehicle", choices=("copter", "car"), default="copter", help="channel map preset")
    f.add_argument("--mode", default=None, help="mode to set first (LOITER, ALT_HOLD, GUIDED; HOLD, MANUAL)")
    f.add_argument("--arm", action="store_true", help="arm before flying")
    f.add_argument("--disarm", action="store_true", help="disarm after flying")
    f.add_argument("--disarm-on-abort", action="store_true", help="disarm on an error or Ctrl-C")
    f.add_argument("--sticks", type=_sticks, default=[0.0, 0.0, 0.0, 0.0], help="roll,pitch,throttle,yaw in [-1, 1]")
    f.add_argument("--duration", type=float, default=5.0, help="seconds of policy output")
    f.add_argument("--rate", type=float, default=20.0, help="override rate, 10-50 Hz")
    f.add_argument("--max-speed", type=float, default=None, help="hard cap on commanded speed, m/s")
    f.add_argument(
        "--full-stick-speed",
        type=float,
        default=None,
        help="speed at full stick, m/s (default: the vehicle's LOIT_SPEED / CRUISE_SPEED)",
    )
    f.add_argument("--perception-timeout", type=float, default=0.5)
    f.add_argument("--link-timeout", type=float, default=3.0)
    f.add_argument("--tlog", default=None, help="record the flight as a .tlog (both directions)")
    return p


def _sim(a) -> int:
    from .sim.vehicle import SimVehicle

    sim = SimVehicle(a.params or a.vehicle, a.listen, seed=a.seed, sysid=a.sysid)
    print(f"mavdeploy sim: {sim.kind} (sysid {a.sysid}) on {a.listen}; Ctrl-C stops", file=sys.stderr, flush=True)
    try:
        sim.run()
    except KeyboardInterrupt:
        pass
    finally:
        sim.close()
    return 0


def _connect(a, tlog=None) -> VehicleLink:
    return VehicleLink(a.connection, baud=a.baud, source_system=a.gcs_sysid, tlog=tlog).connect(a.timeout)


def _status(a) -> int:
    with _connect(a) as link:
        time.sleep(0.6)  # one round of telemetry
        s = link.state
        print(
            json.dumps(
                {
                    "mode": s.mode,
                    "armed": s.armed,
                    "position": s.position,
                    "velocity": s.velocity,
                    "attitude": [s.roll, s.pitch, s.yaw],
                    "battery_voltage": s.battery_voltage,
                }
            )
        )
    return 0


def _fly(a) -> int:
    link = _connect(a, tlog=a.tlog)
    try:
        if a.mode:
            link.set_mode(a.mode)
        if a.arm:
            link.arm()
        full = a.full_stick_speed
        if a.max_speed is not None and full is None:
            name = "LOIT_SPEED" if a.vehicle == "copter" else "CRUISE_SPEED"
            value = link.read_param(name)
            full = value / 100.0 if name == "LOIT_SPEED" else value
        preset = ChannelMap.copter if a.vehicle == "copter" else ChannelMap.rover
        cmap = preset(max_speed=a.max_speed, **({"full_stick_speed": full} if full else {}))
        cfg = PilotConfig(
            rate_hz=a.rate,
            perception_timeout=a.perception_timeout,
            link_timeout=a.link_timeout,
            disarm_on_abort=a.disarm_on_abort,
        )
        with Pilot(link, cmap, cfg) as pilot:
            t_end = time.monotonic() + a.duration
            while time.monotonic() < t_end:
                pilot.command(a.sticks)
                time.sleep(1.0 / PERCEPTION_HZ)
        if a.disarm:
            link.disarm()
        s = link.state
        print(
            json.dumps(
                {
                    "mode": s.mode,
                    "armed": s.armed,
                    "position": s.position,
                    "velocity": s.velocity,
                    "overrides_sent": pilot.sent,
                    "events": [e.kind for e in pilot.events],
                }
            )
        )
    finally:
        link.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="mavdeploy: %(message)s")
    try:
        return {"sim": _sim, "status": _status, "fly": _fly}[a.command](a)
    except KeyboardInterrupt:
        print("mavdeploy: interrupted", file=sys.stderr)
        return 130
    except (LinkError, ParamsError, ValueError, OSError) as e:
        print(f"mavdeploy: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
