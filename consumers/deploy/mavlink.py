"""pymavlink, always speaking MAVLink 2 with the ardupilotmega dialect.

pymavlink picks its wire protocol once, from the environment, when ``mavutil`` is first imported
(``MAVLINK20``). Every module of this package imports ``mavutil`` from here, so the deploy link and
the simulated vehicle both speak MAVLink 2 (what ArduPilot sends since 4.0) whichever was imported
first; a process that already loaded MAVLink 1 is switched with ``mavutil.set_dialect``.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # imported earlier without MAVLINK20
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("ardupilotmega")

mavlink = mavutil.mavlink

#: RC_CHANNELS_OVERRIDE field values with a meaning of their own (MAVLink common.xml).
RELEASE = 0  # give the channel back to the RC receiver
UNCHANGED = 65535  # UINT16_MAX: leave the channel as it is

COPTER_MODES = {name: num for num, name in mavutil.mode_mapping_acm.items()}
ROVER_MODES = {name: num for num, name in mavutil.mode_mapping_rover.items()}


def modes_for(mav_type: int) -> dict[str, int]:
    """ArduPilot's mode name -> custom_mode table for a vehicle type (pymavlink's own tables)."""
    table = mavutil.mode_mapping_byname(mav_type)
    if not table:
        raise ValueError(f"no ArduPilot mode table for MAV_TYPE {mav_type}")
    return dict(table)
