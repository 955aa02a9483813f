"""Perception (image -> depth) and policies (depth -> sticks) the benchmark can fly.

A perception turns the rendered frame (the modalities it asks for) into what the policy reads
(``depth``, ``obstacle``); a
policy is ``decide(observation, goal, dt) -> (sticks, safe point)`` (``goal``: a :class:`Goal`, where the
task's goal is seen from the frame's pose): sticks are roll, pitch,
throttle, yaw in [-1, 1] (mavdeploy's convention), the safe point the image point (u, v) the policy
heads for as the free region's centre (NaN for policies without one), scored against the task's ideal. Both are made
fresh per episode, so an episode depends only on its seed.

- ``gt``: the exact ray-cast depth of the scene at the vehicle's pose (the upper bound) and, where
  the scene has moving obstacles, their exact mask (``obstacle``, the dodge scene's ``imo_mask``).
- ``ajna`` / ``dis_medium``: the ``score`` map of Ajna's flow uncertainty (the shipped CPU-trained
  checkpoint) or OpenCV DIS's forward-backward inconsistency over consecutive RGB frames (one
  perception period apart) and the ``obstacle`` mask thresholded from it.
- ``tinydepth``: TinyDepth-S (thesis ch. 5) on the vehicle's default TinyDepth rig (:data:`RIG_SIZE`
  pixels square, 45°, level along the heading, with a co-located 45° 8x8 ToF — tinydepth_pile.toml's
  sensors): views C1 = the current frame, C2 = the previous perception frame, the two ToF readings
  (WorldGen's realistic VL53L5CX model by default, or the exact one: :class:`TinyDepthPerception`),
  -> the C1 depth (0-4 m). Its camera is
  not the scene's: the policy steers in its pixels (the goal projected into it).
- ``hold``: neutral sticks (Loiter holds position): the reference a dodge scene must hit.
- ``straight``: constant forward stick, no perception used: it flies into the first obstacle.
- ``depth``: mavdeploy's ``navigate_depth`` (thesis eq. 5.9-5.10) through a ``NavigationController``
  yawing towards the direction, a constant forward stick.
- ``gap`` (GapFlyt, thesis 2.3.5 / 5.3.2.2): find the gap B (from depth: what lies behind the
  wall, :func:`gap_regions`; from a flow-uncertainty ``score``: ``ajna.apply.gap_mask``), track it
  (:class:`GapTracker`), take its safe point x_s (:func:`gap_point`), and roll and climb through a
  ``NavigationController`` to bring x_s to the image centre while approaching slowly, the nearer
  the better centred (:data:`GAP_ALIGN`); once the gap fills the view, straight on. With no gap in
  view it holds position.
- ``uncertainty``: mavdeploy's ``navigate_uncertainty`` (thesis eq. 2.22-2.25) on the flow-uncertainty
  ``score`` (Ajna's, or DIS's inconsistency) in the neighbourhood N around the goal pixel, through the
  same yaw controller as ``depth``.
- ``drive`` (the car on the street, thesis 5.3.1.1): per image column the clearance (the
  :data:`DRIVE_QUANTILE` quantile of the depth above the horizon, where a level camera sees only what
  stands taller than itself, never the road), made a corridor as wide as :data:`DRIVE_CORRIDOR` of the
  image; head for the free corridor (clear to the goal or z_safe, the nearer) whose bearing is nearest
  the goal's bearing from the vehicle's pose (odometry: the goal is steered to wherever it is, behind
  or out of view, not only where it projects), or the clearest one when none is free. Steering is a
  damped P law on that bearing (:data:`DRIVE_TURN_GAIN`, turn rate per radian); throttle by the
  clearance straight ahead (full at z_safe, none at :data:`DRIVE_STOP`, where the car turns in place),
  by the heading error (cosine: it turns before it drives off the line) and by the goal's distance
  (slowing within :data:`DRIVE_SLOW` of it, so it turns into the goal circle rather than around it);
  the obstacles of the last 3 s, remembered in the odometry frame (:class:`Driver`), stop it too once
  they are beside it, out of the camera's 70° view, and in its way.
- ``dodge``: mavdeploy's ``dodge_direction`` over the obstacle mask's last centroids (thesis 2.3.3):
  full stick across the obstacle's predicted image path, neutral while nothing is seen.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from scipy import ndimage
from skimage.filters import threshold_otsu

from ajna.apply import gap_mask, imo_mask
from ajna.baselines import run_baseline
from ajna.data import stack_frames
from mavdeploy.policies import (
    PID,
    NavigationController,
    centroid,
    dodge_direction,
    dodge_sticks,
    image_error,
    image_velocity,
    largest_blob,
    navigate_depth,
    navigate_uncertainty,
)
from mavdeploy.sim.params import DriveSection
from tinydepth.data import linear_to_srgb
from worldgen.scene import Camera

PERCEPTIONS = ("gt", "ajna", "dis_medium", "tinydepth")
POLICIES = ("hold", "straight", "depth", "uncertainty", "dodge", "gap", "drive")
# what each perception's observation holds (gt's obstacle mask: the thrown objects, in the dodge scene) and
# what each policy reads: one of the alternatives (the gap policy flies on depth or on the uncertainty score)
GIVES = {
    "gt": {"depth", "obstacle"},
    "ajna": {"score", "obstacle"},
    "dis_medium": {"score", "obstacle"},
    "tinydepth": {"depth"},
}
NEEDS: dict[str, list[set[str]]] = {
    "hold": [set()],
    "straight": [set()],
    "depth": [{"depth"}],
    "drive": [{"depth"}],
    "uncertainty": [{"score"}],
    "dodge": [{"obstacle"}],
    "gap": [{"depth"}, {"score"}],
}


def check_pair(perception: str, policy: str) -> None:
    """Refuse, before anything is flown or written, a policy that reads what the perception does not give."""
    if not any(need <= GIVES[perception] for need in NEEDS[policy]):
        wants = " or ".join("+".join(sorted(n)) for n in NEEDS[policy])
        raise ValueError(
            f"--policy {policy}: reads {wants}, which --perception {perception} does not give "
            f"(it gives {', '.join(sorted(GIVES[perception]))})"
        )


NO_POINT = np.full(2, np.nan)
DODGE_HISTORY = 3  # centroids the image velocity is fitted to (thesis 2.3.3)
# forward stick: 1 m/s at ArduCopter's default LOIT_SPEED of 5 m/s (at 1.5 m/s, half the forests were hit
# with the 1/8 s latency)
FORWARD = 0.2
CAR_FORWARD = 0.8  # the rover's forward (throttle) stick: 0.8 m/s at the Tiny Car's 1 m/s CRUISE_SPEED
DRIVE_Z_SAFE = 3.0  # metres: the car's free clearance (within TinyDepth-S's 4 m range; at 2 m it clipped parked cars)
DRIVE_STOP = 0.6  # metres of clearance ahead at which the car stops and turns in place
DRIVE_CORRIDOR = 0.6  # of the image width: the columns a free corridor spans (the car and a wide margin, at 3 m)
DRIVE_QUANTILE = 0.0  # of a column's depths above the horizon: the nearest (0.1 clipped the parked cars' corners)
# rad/s of turn rate per radian of bearing to the corridor: with the decision one 1/8 s period behind
# its frame, K * T = 1/4 is the critically damped P gain (the former 2 stick per half-width, ~5 rad/s per
# radian at 70 degrees, oscillated)
DRIVE_TURN_GAIN = 2.0
DRIVE_SLOW = 2.0  # metres from the goal within which the car slows, linearly ...
DRIVE_CREEP = 0.4  # ... to this forward stick at the goal (above the throttle's deadzone)
DRIVE_MEMORY = 24  # perception frames (3 s at 8 Hz) whose obstacles the car remembers once out of view
DRIVE_HALF_WIDTH = 0.5  # metres: the car's 0.3 m collision radius and a 0.2 m margin, its swept band ahead
DRIVE_ESCAPE = math.radians(30.0)  # the least turn away from a remembered obstacle that blocks the way
DRIVE_ESCAPE_MARGIN = 0.1  # metres beyond DRIVE_STOP at which a remembered obstacle counts as blocking
DRIVE_RECALL = 4.0  # metres: nearer obstacles are remembered (beyond, they come back into view first)
TURN_RATE = math.radians(DriveSection().turn_rate)  # rad/s at full steering stick (the Tiny Car's 120 deg/s)
YAW_GAIN = 2.5  # yaw stick per unit of horizontal image error (tuned on forest scenes at 0.3 obstacles/m^2)
MAX_RANGE = 20.0  # metres: what every perception reports where it sees nothing nearer
Z_SAFE = 3.0  # metres: depth policy's safe distance (eq. 5.9)
NEIGHBOURHOOD = 0.25  # uncertainty policy's N around the goal pixel: radius, fraction of the width (the forest spec's)
GAP_FORWARD = 0.16  # forward stick through a gap: 0.8 m/s, time to centre before the wall
GAP_GAIN = 0.6  # roll / throttle stick per unit of image error to the safe point
GAP_ALIGN = 0.3  # image error (half-widths) to the safe point at which the approach stops
GAP_MARGIN = 0.2  # metres behind the wall (the near class's 90th percentile depth): seen through a gap
GAP_BEHIND = 0.5  # metres the gap's median depth must lie beyond its surroundings' to be a gap


@dataclass(frozen=True)
class Goal:
    """The task's goal as a policy sees it from a frame's pose: ``pixel``, where it projects (the image
    centre when there is none or it is behind the camera: image-space policies steer to it);
    ``position``, the goal in that camera's frame (metres, x right, y down, z forward; None: no goal);
    ``K``, that camera's intrinsics; ``pose``, its camera-to-world (the vehicle's odometry at the frame)."""

    pixel: np.ndarray
    position: np.ndarray | None
    K: np.ndarray
    pose: np.ndarray | None = None

    @property
    def bearing(self) -> float:
        """Radians from the optical axis to the goal about the vertical, positive to the right (0: no goal)."""
        return 0.0 if self.position is None else math.atan2(self.position[0], self.position[2])

    @property
    def distance(self) -> float:
        """Horizontal metres to the goal (inf: no goal)."""
        return math.inf if self.position is None else math.hypot(self.position[0], self.position[2])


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

    def __init__(self, name: str, checkpoint: str | Path | None = None):
        self.name, self._previous = name, None
        if name == "ajna":
            from ajna.predict import Predictor

            # the shipped default (consumers/ajna/recipe.sh) unless --checkpoint names other weights
            self._predictor = Predictor.from_checkpoint(default_ajna_checkpoint(checkpoint))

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
        if previous is None:  # no pair yet: nothing seen, uniformly
            return {"obstacle": np.zeros(rgb.shape[1:], dtype=bool), "score": np.ones(rgb.shape[1:])}
        score = self.score(stack_frames(previous, rgb))
        return {"obstacle": imo_mask(score), "score": score}


RIG_SIZE = 64  # TinyDepth rig camera, pixels square: the shipped TinyDepth-S is trained at 64
RIG_FOV = 45.0  # degrees, camera and ToF (the thesis's 45° setup)


def default_ajna_checkpoint(checkpoint: str | Path | None = None) -> Path:
    """The Ajna weights flown: ``checkpoint``, else the shipped default (``consumers/ajna/weights/ajna_default.pt``)."""
    from ajna.predict import DEFAULT_CHECKPOINT

    path = Path(checkpoint) if checkpoint else DEFAULT_CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"--checkpoint: {path}: no Ajna checkpoint")
    return path


def default_tinydepth_checkpoint() -> Path:
    """tinydepth's shipped default weights (``consumers/tinydepth/weights/tinydepth-s.pt``)."""
    import tinydepth

    return Path(tinydepth.__file__).resolve().parent / "weights" / "tinydepth-s.pt"


TOFS = ("realistic", "exact")  # the rig's ToF model (--tof); realistic: the honest default
TOF_AMBIENT = (0.0, 0.1)  # realistic ToF's ambient light, uniform per episode: dark room to office light (the
#                           range TinyDepth's recipe renders its realistic readings with); daylight (>= 0.5) not flown


class TinyDepthPerception:
    """TinyDepth-S on two consecutive views of the rig camera and their ToF readings (module docstring).

    The ToF shares the rig camera's field of view, so its zones are the camera's 8x8 pixel blocks.
    ``tof="realistic"`` reads it with WorldGen's VL53L5CX model (``worldgen.sensors.tof.read_realistic``:
    each ray's return from its surface's reflectance and incidence, photon noise, the no-target and
    sigma cuts) at an ambient light drawn per episode from :data:`TOF_AMBIENT` with the episode's ``seed``,
    reading at the perception's frame (the sensor's 15 Hz outpaces the 8 Hz loop; its integration window
    is not modelled); ``tof="exact"`` is the exact, noise-free reading (the upper bound)."""

    name = "tinydepth"

    def __init__(self, checkpoint: str | Path | None = None, tof: str = "realistic", seed: int = 0):
        from tinydepth.train import load_model
        from worldgen.spec.sensors import RealisticTof, TofSensor

        if tof not in TOFS:
            raise ValueError(f"--tof: one of {', '.join(TOFS)}, got {tof!r}")
        path = Path(checkpoint) if checkpoint else default_tinydepth_checkpoint()
        if not path.is_file():
            raise FileNotFoundError(
                f"--checkpoint: {path}: no TinyDepth checkpoint (tinydepth ships none here; "
                f"train one with `tinydepth train` and pass --checkpoint)"
            )
        self.model = load_model(path).eval()
        if RIG_SIZE % self.model.multiple:
            raise ValueError(
                f"{path}: the model needs sides that are multiples of {self.model.multiple}, the rig has {RIG_SIZE}"
            )
        self.realistic = tof == "realistic"
        self.tof = TofSensor(
            kind="tof",
            name="l5",
            zones=8,
            fov=RIG_FOV,
            samples_per_zone=RIG_SIZE // 8,
            realistic=RealisticTof() if self.realistic else None,
        )
        self._rng = np.random.default_rng(seed)
        self._ambient = float(self._rng.uniform(*TOF_AMBIENT)) if self.realistic else 0.0
        self._previous = None

    def camera(self, world) -> Camera:
        f = RIG_SIZE / 2 / math.tan(math.radians(RIG_FOV) / 2)
        K = np.array([[f, 0, RIG_SIZE / 2], [0, f, RIG_SIZE / 2], [0, 0, 1]])
        return Camera("tinydepth", RIG_SIZE, RIG_SIZE, K, np.eye(4)[None])

    def modalities(self, world) -> tuple[str, ...]:
        return ("rgb", "depth", "normals", "instance") if self.realistic else ("rgb", "depth")

    def reading(self, frame: dict, world) -> tuple[torch.Tensor, torch.Tensor]:
        """(value, valid) of the rig's ToF for this frame: metres and the zones with a target."""
        from worldgen.sensors.tof import STATUS_VALID, measure, ray_gain, read_realistic

        if self.realistic:
            materials = {o.instance_id: o.material for o in world.scene.objects}
            K = self.camera(world).K
            gain = ray_gain(frame["normals"], frame["instance"], materials, K, self.tof.realistic.specular_ratio)
            r = read_realistic(frame["depth"], gain, self.tof, self._ambient, 0.0, 0.0, self._rng)
            value, valid = r["tof_depth"], r["tof_status"] == STATUS_VALID
        else:
            m = measure(frame["depth"], self.tof)  # exact and noise-free
            value, valid = m["value"], (m["returned"] >= self.tof.min_returns) & (m["value"] > 0)
        return torch.from_numpy(np.where(valid, value, 0.0)).float(), torch.from_numpy(valid)

    @torch.no_grad()
    def __call__(self, frame: dict, world) -> dict:
        from tinydepth.predict import prepare_input

        rgb = linear_to_srgb(torch.from_numpy(np.ascontiguousarray(frame["rgb"])).permute(2, 0, 1).float())
        reading = self.reading(frame, world)
        previous, self._previous = self._previous or (rgb, reading), (rgb, reading)
        x = prepare_input(rgb, previous[0], reading, previous[1], RIG_SIZE)
        return {"depth": ranged(self.model(x)[0, 0].numpy())}


def make_perception(name: str, checkpoint: str | Path | None = None, tof: str = "realistic", seed: int = 0):
    """A perception: ``modalities(world)`` it needs rendered, ``(frame, world) -> observation``; with a
    ``camera(world)`` method, rendered by that camera of the rig instead of the scene's. ``tof`` and
    ``seed`` (the episode's: the realistic ToF's draws) apply to TinyDepth's rig."""
    if name == "gt":
        return GroundTruth()
    if name in ("ajna", "dis_medium"):
        return FlowUncertainty(name, checkpoint)
    if name == "tinydepth":
        return TinyDepthPerception(checkpoint, tof, seed)
    raise ValueError(f"--perception: one of {', '.join(PERCEPTIONS)}, got {name!r}")


def gap_regions(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(labels of the far regions, the near mask) of a depth map split at Otsu's threshold, as
    mavdeploy's ``split_gap`` splits it, but every far 8-connected region kept (holes filled). A map
    whose two classes lie less than ``GAP_BEHIND`` apart is one surface, all one region (inside a
    gap, only what lies behind it is seen)."""
    d = np.asarray(depth, np.float64)
    far = d > threshold_otsu(d) if np.ptp(d) > 0 else np.zeros(d.shape, bool)
    if not far.any() or far.all() or d[far].mean() - d[~far].mean() < GAP_BEHIND:
        return np.ones(d.shape, np.int32), np.zeros(d.shape, bool)
    far = d > np.percentile(d[~far], 90) + GAP_MARGIN  # behind the wall: also the floor just behind it
    labels, _ = ndimage.label(far, structure=np.ones((3, 3)))
    filled = np.zeros_like(labels)
    for k in range(1, labels.max() + 1):
        filled[ndimage.binary_fill_holes(labels == k) & (filled == 0)] = k
    return filled, ~far


class GapTracker:
    """Which region is the gap: before one is found, the largest far region that lies wholly inside
    the image (a hole seen with the wall around it, not the background beside the wall's edge) and
    ``GAP_BEHIND`` farther than its surroundings; after, the far region at or nearest the last safe
    point (GapFlyt tracks the gap it chose). From a flow-uncertainty ``score`` the gap is
    ``ajna.apply.gap_mask`` (its largest component). ``committed`` once the tracked gap reaches the
    image's edge (close to the wall: the rest of the way is straight on)."""

    def __init__(self):
        self.last: np.ndarray | None = None
        self.committed = False  # the tracked gap has grown to the image's edge: no more corrections

    def __call__(self, obs: dict) -> np.ndarray:
        if "depth" not in obs:
            gap = gap_mask([obs["score"]])
            self.committed = self.last is not None and _touches_border(gap)
            return gap
        depth = obs["depth"]
        labels, near = gap_regions(depth)
        h, w = depth.shape
        ids = list(range(1, labels.max() + 1))
        if self.last is None:
            inner = [k for k in ids if not _touches_border(labels == k) and _behind(depth, labels == k, near)]
            best = max(inner, key=lambda k: (labels == k).sum(), default=None)
        else:
            u, v = np.clip(self.last.astype(int), 0, [w - 1, h - 1])
            ii, jj = np.mgrid[0:h, 0:w]
            dist = {
                k: float(
                    np.min((jj[labels == k] + 0.5 - self.last[0]) ** 2 + (ii[labels == k] + 0.5 - self.last[1]) ** 2)
                )
                for k in ids
            }
            best = labels[v, u] if labels[v, u] else min(dist, key=dist.get, default=None)
            self.committed = best is not None and _touches_border(labels == best)
        return (labels == best) if best else np.zeros(depth.shape, bool)


def gap_point(gap: np.ndarray) -> np.ndarray:
    """Where to fly through ``gap``: the gap pixel farthest from its rim (the centre of the gap's
    largest inscribed circle as seen: the point with the most room for the robot). Eq. 5.12's x_s (the
    median of the wall band around the gap, ``ajna.apply.safe_point``) is what the task scores the point
    against; steered to, it put the robot on the rim of the generator's irregular holes in half of 20
    scenes, the inscribed centre in none."""
    inside = cv2.distanceTransform(np.pad(gap, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    y, x = np.unravel_index(int(np.argmax(inside)), inside.shape)
    return np.array([x + 0.5, y + 0.5])


def _touches_border(m: np.ndarray) -> bool:
    return bool(m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())


def _behind(depth: np.ndarray, gap: np.ndarray, near: np.ndarray) -> bool:
    """The gap's median depth lies GAP_BEHIND beyond that of the near pixels in its band (FORMAT's F)."""
    ii, jj = np.nonzero(gap)
    hi, hj = (ii.max() - ii.min() + 1) // 2 + 1, (jj.max() - jj.min() + 1) // 2 + 1
    band = np.zeros_like(gap)
    band[max(ii.min() - hi, 0) : ii.max() + hi + 1, max(jj.min() - hj, 0) : jj.max() + hj + 1] = True
    around = band & near
    return bool(around.any() and np.median(depth[gap]) >= np.median(depth[around]) + GAP_BEHIND)


def obstacle_points(depth: np.ndarray, goal: Goal) -> np.ndarray:
    """World points (N, 3) of each image column's nearest obstacle above the horizon within DRIVE_RECALL."""
    h, w = depth.shape
    upper = depth[: h // 2]
    rows = np.argmin(upper, axis=0)
    d = upper[rows, np.arange(w)].astype(np.float64)
    keep = d < DRIVE_RECALL
    pix = np.stack([np.arange(w)[keep] + 0.5, rows[keep] + 0.5, np.ones(int(keep.sum()))])
    cam = (np.linalg.inv(goal.K) @ pix) * d[keep]  # the depth is the camera's z
    return (goal.pose[:3, :3] @ cam + goal.pose[:3, 3:4]).T


def band_ahead(points: np.ndarray, pose: np.ndarray) -> tuple[float, float]:
    """(metres ahead, metres right) of the nearest of ``points`` (world) in the car's swept band
    (half-width DRIVE_HALF_WIDTH) as seen from ``pose``: obstacles beside the car, out of the camera's
    view, count; (inf, 0) when the band is empty."""
    cam = (points - pose[:3, 3]) @ pose[:3, :3]
    band = np.flatnonzero((np.abs(cam[:, 0]) < DRIVE_HALF_WIDTH) & (cam[:, 2] > 0))
    if not len(band):
        return math.inf, 0.0
    k = band[np.argmin(cam[band, 2])]
    return float(cam[k, 2]), float(cam[k, 0])


def drive(
    depth: np.ndarray,
    goal: Goal,
    z_safe: float = DRIVE_Z_SAFE,
    forward: float = CAR_FORWARD,
    remembered: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``drive`` policy's sticks (forward on pitch, steering on yaw) and the corridor's image point;
    ``remembered``: world points of obstacles seen lately (:func:`obstacle_points`), which also stop the car."""
    h, w = depth.shape
    fx, cx = goal.K[0, 0], goal.K[0, 2]
    clearance = np.quantile(depth[: h // 2], DRIVE_QUANTILE, axis=0)  # rows above the horizon (cy = h / 2)
    corridor = ndimage.minimum_filter1d(clearance, max(1, round(DRIVE_CORRIDOR * w)), mode="nearest")
    cols = np.arange(w) + 0.5
    bearings = np.arctan((cols - cx) / fx)
    need = max(min(z_safe, goal.distance), DRIVE_STOP)  # clear up to the goal is clear enough
    free = np.flatnonzero(corridor >= need)
    c = free[np.argmin(np.abs(bearings[free] - goal.bearing))] if len(free) else int(np.argmax(corridor))
    # the way to the goal is free (its column, or the edge it lies beyond out of view): head for the goal
    # itself, however far round (in place when it is behind); else for the free corridor's bearing
    target = goal.bearing if len(free) and c == np.argmin(np.abs(bearings - goal.bearing)) else float(bearings[c])
    ahead = float(corridor[w // 2 - 1 : w // 2 + 1].min())
    if remembered is not None and len(remembered):
        z, x = band_ahead(remembered, goal.pose)
        if z < ahead:
            ahead = z
            if z < DRIVE_STOP + DRIVE_ESCAPE_MARGIN and (target * x > 0 or abs(target) < DRIVE_ESCAPE):
                # what stops the car is beside it, out of view, while the view says on: turn away from it
                # (in place), or it would wait there for ever
                target = -math.copysign(max(abs(target), DRIVE_ESCAPE), x)
    steer = float(np.clip(DRIVE_TURN_GAIN * target / TURN_RATE, -1.0, 1.0))
    speed = forward * float(np.clip((ahead - DRIVE_STOP) / (z_safe - DRIVE_STOP), 0.0, 1.0))
    speed *= max(0.0, math.cos(target))  # turn first, then drive (in place when the goal is abeam or behind)
    speed *= min(1.0, max(DRIVE_CREEP / forward, goal.distance / DRIVE_SLOW))  # slow into the goal circle
    return np.array([0.0, speed, 0.0, steer]), np.array([cols[c], h / 2])


class Driver:
    """The ``drive`` policy with its memory: the obstacles of the last DRIVE_MEMORY frames, so that one
    beside the car, out of the camera's view while it turns, still stops it from driving into it."""

    def __init__(self, z_safe: float = DRIVE_Z_SAFE, forward: float = CAR_FORWARD):
        self.z_safe, self.forward, self.seen = z_safe, forward, []

    def __call__(self, obs: dict, goal: Goal, dt: float) -> tuple[np.ndarray, np.ndarray]:
        depth = obs["depth"]
        self.seen = [*self.seen[-(DRIVE_MEMORY - 1) :], obstacle_points(depth, goal)]
        return drive(depth, goal, self.z_safe, self.forward, np.concatenate(self.seen))


def make_policy(name: str, z_safe: float | None = None, forward: float = FORWARD) -> Callable:
    """A policy (module docstring); ``forward`` is the vehicle's forward stick (the copter's or the car's)."""
    if name == "hold":
        return lambda obs, goal, dt: (np.zeros(4), NO_POINT)
    if name == "straight":
        return lambda obs, goal, dt: (np.array([0.0, forward, 0.0, 0.0]), NO_POINT)
    if name == "drive":
        return Driver(DRIVE_Z_SAFE if z_safe is None else z_safe, forward)
    if name == "depth":
        ctl = NavigationController(PID(YAW_GAIN, 0.0, 0.1, output_limit=1.0), None, lateral="yaw", forward=forward)

        def decide(obs, goal, dt):
            depth = obs["depth"]
            direction = navigate_depth(depth, goal.pixel, z_safe=Z_SAFE if z_safe is None else z_safe)
            return ctl.update(direction, depth.shape, dt), np.asarray(direction.local, np.float64)

        return decide
    if name == "uncertainty":
        ctl = NavigationController(PID(YAW_GAIN, 0.0, 0.1, output_limit=1.0), None, lateral="yaw", forward=forward)

        def decide(obs, goal, dt):
            score = obs["score"]
            direction = navigate_uncertainty(score, goal.pixel, radius=NEIGHBOURHOOD * score.shape[1])
            return ctl.update(direction, score.shape, dt), np.asarray(direction.local, np.float64)

        return decide
    if name == "gap":
        ctl = NavigationController(
            PID(GAP_GAIN, 0.0, 0.05, output_limit=1.0),
            PID(GAP_GAIN, 0.0, 0.05, output_limit=1.0),
            lateral="roll",
            forward=GAP_FORWARD,
        )

        track = GapTracker()

        def decide(obs, goal, dt):
            gap = None if track.committed else track(obs)
            if track.committed:  # the gap has filled the view: straight on through the point centred last
                return np.array([0.0, GAP_FORWARD, 0.0, 0.0]), NO_POINT
            if not gap.any():
                ctl.reset()
                return np.zeros(4), NO_POINT
            point = track.last = gap_point(gap)
            sticks = ctl.update(point, gap.shape, dt)
            # approach only while centred: full forward stick at the centre, none GAP_ALIGN away
            sticks[1] = GAP_FORWARD * max(0.0, 1.0 - float(np.linalg.norm(image_error(point, gap.shape))) / GAP_ALIGN)
            return sticks, point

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
