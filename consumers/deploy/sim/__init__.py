"""The simulated vehicle: dynamics, parameters and the MAVLink endpoint that speaks for them."""

from .dynamics import VehicleState
from .params import ParamsError, SimParams, load_params
from .vehicle import SimVehicle

__all__ = ["ParamsError", "SimParams", "SimVehicle", "VehicleState", "load_params"]
