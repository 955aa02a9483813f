"""Policies: pure functions and small controllers from numpy perception outputs to sticks.

Inputs are what the models predict (metric depth, masks, flow uncertainty, 8x8 ToF readings) as
numpy arrays; outputs are image points or sticks for ``Pilot.command``. Equation numbers are the
thesis's (ch. 2.3 and 5.3).
"""

from .attention import DIRECTIONS, nearest_direction
from .dodge import dodge_direction, dodge_sticks, image_velocity, obstacle_mask
from .gap import safe_point, split_gap
from .navigation import Direction, NavigationController, depth_gamma, navigate_depth, navigate_uncertainty, safe_mask
from .pid import PID
from .regions import centroid, image_error, largest_blob

__all__ = [
    "DIRECTIONS",
    "Direction",
    "NavigationController",
    "PID",
    "centroid",
    "depth_gamma",
    "dodge_direction",
    "dodge_sticks",
    "image_error",
    "image_velocity",
    "largest_blob",
    "navigate_depth",
    "navigate_uncertainty",
    "nearest_direction",
    "obstacle_mask",
    "safe_mask",
    "safe_point",
    "split_gap",
]
