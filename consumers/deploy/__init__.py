"""mavdeploy: deploy perception policies on ArduPilot vehicles over MAVLink (thesis 2.3.1, 5.3.1).

The robots fly ArduPilot in Loiter; a companion computer turns the policy's outputs into
RC_CHANNELS_OVERRIDE. This package is that companion side plus a simulated vehicle to fly it
against; it reads no dataset, only the policies' numpy inputs (depth, masks, uncertainty).

- ``VehicleLink``: the pymavlink connection (heartbeats, mode, arming, telemetry, .tlog);
- ``ChannelMap`` + ``Pilot``: sticks -> PWM at a fixed rate, with the fail-safes;
- ``mavdeploy.sim.SimVehicle``: an ArduCopter / ArduRover stand-in on a real MAVLink endpoint;
- ``mavdeploy.policies``: PID, navigation from depth or uncertainty, gap, attention, dodge.
"""

from .channels import AXES, Channel, ChannelMap
from .link import CommandFailed, LinkError, VehicleLink
from .mavlink import RELEASE, UNCHANGED
from .pilot import Pilot, PilotConfig, PilotEvent
from .telemetry import Telemetry
from .tlog import TlogRecorder

__all__ = [
    "AXES",
    "Channel",
    "ChannelMap",
    "CommandFailed",
    "LinkError",
    "Pilot",
    "PilotConfig",
    "PilotEvent",
    "RELEASE",
    "Telemetry",
    "TlogRecorder",
    "UNCHANGED",
    "VehicleLink",
]
