"""Perception (image -> depth) and policies (depth -> sticks) the benchmark can fly.

A perception turns the rendered frame (the modalities it asks for) into what the policy reads
(``depth``, ``obstacle``); a
policy is ``decide(observation, goal_pixel, dt) -> (sticks, safe point)``: sticks are roll, pitch,
throttle, yaw in [-1, 1] (mavdeploy's convention), the safe point the image point (u, v) the policy
heads for as the free region's centre (NaN for policies without one), scored against the task's ideal. Both are made fresh per episode, so an episode depends only on its seed.

- ``gt``: the exact ray-cast depth of the scene at the vehicle's pose (the upper bound) and, where
  the scene has moving obstacles, their exact mask (``obstacle``, the dodge scene's ``imo_mask``).
- ``ajna`` / ``dis_medium``: the ``obstacle`` mask from Ajna's flow uncertainty (the shipped CPU-trained
  checkpoint) or OpenCV DIS's forward-backward inconsistency over consecutive ray-cast RGB frames.
- ``hold``: neutral sticks (Loiter holds position): the reference a dodge scene must hit.
- ``straight``: constant forward stick, no perception used: it flies into the first obstacle.
- ``depth``: mavdeploy's ``navigate_depth`` (thesis eq. 5.9-5.10) through a ``NavigationController``
  yawing towards the direction, a constant forward stick.
- ``dodge``: mavdeploy's ``dodge_direction`` over the obstacle mask's last centroids (thesis 2.3.3):
  full stick across the obstacle's predicted image path, neutral while nothing is seen.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ajna.apply import imo_mask
from ajna.baselines import run_baseline
from ajna.data import stack_frames
from tinydepth.data import linear_to_srgb
from mavdeploy.policies import (PID, NavigationController, centroid, dodge_direction, dodge_sticks, image_velocity,
                                largest_blob, navigate_depth)

PERCEPTIONS = ("gt", "ajna", "dis_medium")
POLICIES = ("hold", "straight", "depth", "dodge")
NO_POINT = np.full(2, np.nan)
DODGE_HISTORY = 3  # centroids the image velocity is fitted to (thesis 2.3.3)
FORWARD = 0.3  # forward stick: 1.5 m/s at ArduCopter's default LOIT_SPEED of 5 m/s
YAW_GAIN = 2.5  # yaw stick per unit of horizontal image error (tuned on forest scenes at 0.3 obstacles/m^2)
MAX_RANGE = 20.0  # metres: what every perception reports where it sees nothing nearer
Z_SAFE = 3.0  # metres: depth policy's safe distance (eq. 5.9)


def ranged(depth: np.ndarray, max_range: float = MAX_RANGE) -> np.ndarray:
    """Depth as a range sensor reports it: no surface (sky) or beyond ``max_range`` reads ``max_range``."""
    d = np.asarray(depth, dtype=np.float32)
    return np.where(np.isfinite(d) & (d > 0), np.minimum(d, max_range), max_range).astype(np.float32)


class GroundTruth:
    """The exact ray-cast depth (ranged), and the moving obstacles' exact mask where the scene has any."""

    name = "gt"

    def modalities(self, world) -> tuple[str, ...]:
        return ("depth", "instance") if world.movers else ("depth",)

    def __call__(self, frame: dict, world) -> dict:
        obs = {"depth": ranged(frame["depth"])}
        if world.movers:
            obs["obstacle"] = np.isin(frame["instance"], world.movers)
        return obs


class FlowUncertainty:
    """Ajna's flow uncertainty (or OpenCV DIS's forward-backward inconsistency, the classical stand-in)
    between the previous and the current ray-cast RGB frame (one perception period apart), thresholded
    as ``ajna apply`` does for the dodge task (``ajna.apply.imo_mask``) into the ``obstacle`` mask.
    The first frame has no pair: nothing is seen."""

    def __init__(self, name: str):
        self.name, self._previous = name, None
        if name == "ajna":
            from ajna.predict import Predictor

            self._predictor = Predictor.from_checkpoint()  # the shipped default (consumers/ajna/recipe.sh)

    def modalities(self, world) -> tuple[str, ...]:
        return ("rgb",)

    def score(self, x: torch.Tensor) -> np.ndarray:
        if self.name == "ajna":
            _, _, std = self._predictor(x[None])
            return std[0].norm(dim=0).numpy()
        return run_baseline(self.name, x)[1][0].numpy()

    def __call__(self, frame: dict, world) -> dict:
        rgb = linear_to_srgb(torch.from_numpy(np.ascontiguousarray(frame["rgb"])).permute(2, 0, 1).float())
        previous, self._previous = self._previous, rgb
        if previous is None:
            return {"obstacle": np.zeros(rgb.shape[1:], dtype=bool)}
        return {"obstacle": imo_mask(self.score(stack_frames(previous, rgb)))}


def make_perception(name: str):
    """A perception: ``modalities(world)`` it needs rendered, ``(frame, world) -> observation``."""
    if name == "gt":
        return GroundTruth()
    if name in ("ajna", "dis_medium"):
        return FlowUncertainty(name)
    raise ValueError(f"--perception: one of {', '.join(PERCEPTIONS)}, got {name!r}")


def make_policy(name: str, z_safe: float | None = None) -> Callable:
    if name == "hold":
        return lambda obs, goal, dt: (np.zeros(4), NO_POINT)
    if name == "straight":
        return lambda obs, goal, dt: (np.array([0.0, FORWARD, 0.0, 0.0]), NO_POINT)
    if name == "depth":
        ctl = NavigationController(PID(YAW_GAIN, 0.0, 0.1, output_limit=1.0), None, lateral="yaw", forward=FORWARD)

        def decide(obs, goal, dt):
            depth = obs["depth"]
            direction = navigate_depth(depth, goal, z_safe=Z_SAFE if z_safe is None else z_safe)
            return ctl.update(direction, depth.shape, dt), np.asarray(direction.local, np.float64)
        return decide
    if name == "dodge":
        seen: list[np.ndarray] = []

        def decide(obs, goal, dt):
            blob = largest_blob(obs["obstacle"])
            if not blob.any():
                seen.clear()
                return np.zeros(4), NO_POINT
            seen.append(centroid(blob))
            del seen[:-DODGE_HISTORY]
            if len(seen) < 2 or not np.any(image_velocity(seen)):
                return np.zeros(4), NO_POINT
            return dodge_sticks(dodge_direction(seen, blob.shape)), NO_POINT
        return decide
    raise ValueError(f"--policy: one of {', '.join(POLICIES)}, got {name!r}")
