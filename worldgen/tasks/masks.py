"""Per-frame task masks and the ideal safe point, from a frame's ground-truth depth and instance ids.

Renderer-independent: the same code runs on the exact ray-cast frames and on Cycles' passes.
A pixel's ray is the camera model's ray through its centre (worldgen.camera_models.unproject), and
its surface point is ``origin + depth·direction`` (the ray parameter is the depth modality).

- ``gap_mask`` (gap): the ray crosses the foreground wall's front plane inside the wall's outline, in
  front of the camera, and its surface lies behind that plane: the pixel looks into a hole (through it,
  or at the hole's 2 cm inner rim), i.e. the hole polygon's image.
- ``free_mask``: gap: a ``gap_mask`` pixel whose crossing lies at least ``robot_radius`` inside a hole
  (a robot centred on that ray clears the hole's rim); forest: no obstacle (the ground does not count)
  within ``free_distance`` metres along the ray.
- ``imo_mask`` (dodge): the pixel sees a thrown object (an independently moving object).

Safe point (pixels, (u, v) with pixel centres at +0.5; NaN where undefined):
- gap: thesis eq. 5.12: with B the largest 8-connected region of ``gap_mask`` and F the foreground-wall
  pixels around it (within B's bounding box grown by half its size on every side: the band GapFlyt
  tracks), x_s = median(F) if |F| >= |B| else median(B) (per-coordinate medians); NaN without a gap.
- forest: thesis ch. 2.3.4: the geometric centre of the largest 8-connected ``free_mask`` region in the
  window N (half-size ``neighbourhood``·W) around where the goal direction meets the image.
"""

from __future__ import annotations

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon

from ..camera_models import pixel_centres, project, unproject
from ..scene import Camera, Scene

# The modalities each task writes per frame (docs/FORMAT.md "Task scenes"); they need depth and instance.
TASK_MODALITIES = {
    "gap": ("gap_mask", "free_mask", "safe_point"),
    "forest": ("free_mask", "safe_point"),
    "dodge": ("imo_mask",),
}
NEEDS = ("depth", "instance")
DEPTH_TOLERANCE = 1e-4  # relative: a surface this far behind the wall's face plane is not the face itself


def world_rays(cam: Camera, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World (origins, directions, valid) of every pixel centre, row-major; depth is the ray parameter."""
    o, d, valid = unproject(cam.model, cam.intrinsics(frame), pixel_centres(cam.width, cam.height), cam.max_angle)
    P = cam.poses[frame]
    return o @ P[:3, :3].T + P[:3, 3], d @ P[:3, :3].T, valid


def _wall_crossing(task, cam: Camera, frame: int):
    """Per pixel: the ray's wall coordinates (a, b), its plane parameter t and whether it crosses the face."""
    o, d, valid = world_rays(cam, frame)
    n = task.wall_normal
    denom = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((task.wall_origin - o) @ n) / denom
    q = o + t[:, None] * d
    ab = (q - task.wall_origin) @ task.wall_axes.T
    hw, hh = task.wall_half_size
    cross = valid & (np.abs(denom) > 1e-12) & (t > 0) & (np.abs(ab[:, 0]) <= hw) & (np.abs(ab[:, 1]) <= hh)
    return ab, t, cross


def gap_masks(task, cam: Camera, frame: int, depth: np.ndarray, instance: np.ndarray) -> dict[str, np.ndarray]:
    ab, t, cross = _wall_crossing(task, cam, frame)
    shape = (cam.height, cam.width)
    d = depth.reshape(-1)
    beyond = ~np.isfinite(d) | (d > t * (1 + DEPTH_TOLERANCE))  # surface behind the front face (float32 depth)
    gap = cross & beyond
    eroded = shapely.union_all([Polygon(p).buffer(-task.robot_radius) for p in task.outlines])
    free = gap.copy()
    free[gap] = shapely.contains_xy(eroded, ab[gap, 0], ab[gap, 1]) if not eroded.is_empty else False
    return {"gap_mask": gap.reshape(shape), "free_mask": free.reshape(shape)}


def forest_masks(task, cam: Camera, frame: int, depth: np.ndarray, instance: np.ndarray) -> dict[str, np.ndarray]:
    _, d, _ = world_rays(cam, frame)
    rng = depth.reshape(-1) * np.linalg.norm(d, axis=1)
    obstacle = np.isin(instance.reshape(-1), [o.instance_id for o in task.obstacles])
    free = ~(obstacle & np.isfinite(rng) & (rng < task.free_distance))
    return {"free_mask": free.reshape(cam.height, cam.width)}


def dodge_masks(task, cam: Camera, frame: int, depth: np.ndarray, instance: np.ndarray) -> dict[str, np.ndarray]:
    return {"imo_mask": np.isin(instance, [t.instance_id for t in task.throws])}


MASKS = {"gap": gap_masks, "forest": forest_masks, "dodge": dodge_masks}


def _largest_region(mask: np.ndarray) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(mask, dtype=bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def _median_uv(mask: np.ndarray) -> np.ndarray:
    i, j = np.nonzero(mask)
    return np.array([np.median(j) + 0.5, np.median(i) + 0.5])


def safe_point(task, scene: Scene, cam: Camera, frame: int, masks: dict, instance: np.ndarray) -> np.ndarray | None:
    """The ideal safe point of this frame (see the module docstring); None for tasks without one."""
    nan = np.full(2, np.nan)
    if task.kind == "gap":
        B = _largest_region(masks["gap_mask"])
        if not B.any():
            return nan
        i, j = np.nonzero(B)
        hi, hj = (i.max() - i.min() + 1) // 2 + 1, (j.max() - j.min() + 1) // 2 + 1
        band = np.zeros_like(B)
        band[max(i.min() - hi, 0) : i.max() + hi + 1, max(j.min() - hj, 0) : j.max() + hj + 1] = True
        F = band & (instance == task.wall_id)
        return _median_uv(F) if F.sum() >= B.sum() else _median_uv(B)
    if task.kind == "forest":
        P = cam.poses[frame]
        goal_cam = (np.asarray(task.goal) - P[:3, 3]) @ P[:3, :3]
        uv, ok = project(cam.model, cam.intrinsics(frame), goal_cam[None], cam.max_angle)
        if not ok[0]:
            return nan
        half = task.neighbourhood * cam.width
        u, v = uv[0]
        j0, j1 = int(np.clip(np.floor(u - half), 0, cam.width)), int(np.clip(np.ceil(u + half), 0, cam.width))
        i0, i1 = int(np.clip(np.floor(v - half), 0, cam.height)), int(np.clip(np.ceil(v + half), 0, cam.height))
        window = np.zeros((cam.height, cam.width), bool)
        window[i0:i1, j0:j1] = True
        region = _largest_region(masks["free_mask"] & window)
        if not region.any():
            return nan
        i, j = np.nonzero(region)
        return np.array([j.mean() + 0.5, i.mean() + 0.5])
    return None


def task_frame(scene: Scene, c: int, frame: int, depth: np.ndarray, instance: np.ndarray) -> dict[str, np.ndarray]:
    """The task modalities of camera ``c`` at ``frame`` (masks and safe point); {} for a scene without a task."""
    task = getattr(scene, "task", None)
    if task is None:
        return {}
    cam = scene.cameras[c]
    out = MASKS[task.kind](task, cam, frame, np.asarray(depth), np.asarray(instance))
    point = safe_point(task, scene, cam, frame, out, np.asarray(instance))
    if point is not None:
        out["safe_point"] = point
    return out


def add_task_outputs(scene: Scene, c: int, frames: list[dict]) -> None:
    """Add the task modalities to each rendered frame of camera ``c`` (which must hold depth and instance)."""
    if getattr(scene, "task", None) is None:
        return
    for f, arrays in enumerate(frames):
        arrays.update(task_frame(scene, c, f, arrays["depth"], arrays["instance"]))
