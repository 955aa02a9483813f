"""Perception (image -> depth) and policies (depth -> sticks) the benchmark can fly.

A perception is ``perceive(world, pose, t) -> dict`` of what the policy reads (``depth``); a
policy is ``decide(observation, goal_pixel, dt) -> sticks`` (roll, pitch, throttle, yaw in [-1, 1],
mavdeploy's convention). Both are made fresh per episode, so an episode depends only on its seed.

- ``gt``: the exact ray-cast depth of the scene at the vehicle's pose (the upper bound).
- ``hold``: neutral sticks (Loiter holds position): the reference a dodge scene must hit.
- ``straight``: constant forward stick, no perception used: it flies into the first obstacle.
- ``depth``: mavdeploy's ``navigate_depth`` (thesis eq. 5.9-5.10) through a ``NavigationController``
  yawing towards the direction, a constant forward stick.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mavdeploy.policies import PID, NavigationController, navigate_depth

PERCEPTIONS = ("gt",)
POLICIES = ("hold", "straight", "depth")
FORWARD = 0.4  # forward stick: 2 m/s at ArduCopter's default LOIT_SPEED of 5 m/s


def make_perception(name: str) -> Callable:
    if name == "gt":
        return lambda world, pose, t: {"depth": world.render(pose, t, ("depth",))["depth"]}
    raise ValueError(f"--perception: one of {', '.join(PERCEPTIONS)}, got {name!r}")


def make_policy(name: str, z_safe: float = 1.5) -> Callable:
    if name == "hold":
        return lambda obs, goal, dt: np.zeros(4)
    if name == "straight":
        return lambda obs, goal, dt: np.array([0.0, FORWARD, 0.0, 0.0])
    if name == "depth":
        ctl = NavigationController(PID(1.2, 0.0, 0.1, output_limit=1.0), None, lateral="yaw", forward=FORWARD)

        def decide(obs, goal, dt):
            depth = obs["depth"]
            return ctl.update(navigate_depth(depth, goal, z_safe=z_safe), depth.shape, dt)
        return decide
    raise ValueError(f"--policy: one of {', '.join(POLICIES)}, got {name!r}")
