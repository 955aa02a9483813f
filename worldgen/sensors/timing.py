"""Temporal upsampling: a scene re-sampled at sub-frame times, for renderers to draw (never image interpolation).

Why pose interpolation rather than re-running the generator at a higher rate: it works for every
generator (physics piles, cities, keyframes, hover jitter that has no in-between) without touching
them, and the sub-frames agree exactly with the recorded frames at the frame times. Between two
recorded poses each body moves as a rigid screw of constant velocity: its reference point (centre of
mass for closed meshes, else the bounding-box centre) moves on the straight line, its rotation by
slerp. That is exact for constant linear and angular velocity; for a body under acceleration a the
position error is at most a·Δt²/8 (≈ 2 mm for free fall between 24 fps frames). Cameras move the same
way about their optical centre (an orbit's chord instead of its arc: 0.1 mm at 30°/s, 2.2 m, 24 fps).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.linalg import polar
from scipy.spatial.transform import Rotation, Slerp

from ..scene import Camera, Scene


def interpolate_poses(poses: np.ndarray, frame: int, s: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(len(s), 4, 4) poses between ``poses[frame]`` (s = 0) and ``poses[frame + 1]`` (s = 1).

    The linear part is split by polar decomposition (rotation x stretch) so scaled poses work too;
    rotation is slerped, stretch and the world position of ``centre`` (local coordinates) are linear.
    """
    A, B = poses[frame], poses[frame + 1]
    s = np.asarray(s, dtype=np.float64)
    out = np.repeat(A[None], len(s), axis=0)
    if np.array_equal(A, B):
        return out
    (Ua, Pa), (Ub, Pb) = polar(A[:3, :3]), polar(B[:3, :3])
    rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([Ua, Ub])))(s).as_matrix()
    stretch = Pa[None] + s[:, None, None] * (Pb - Pa)[None]
    linear = rot @ stretch
    ca, cb = A[:3, :3] @ centre + A[:3, 3], B[:3, :3] @ centre + B[:3, 3]
    c = ca[None] + s[:, None] * (cb - ca)[None]
    out[:, :3, :3] = linear
    out[:, :3, 3] = c - linear @ centre
    out[s == 0.0] = A
    out[s == 1.0] = B
    return out


def _reference_point(mesh) -> np.ndarray:
    try:
        if mesh.is_volume:
            return np.asarray(mesh.center_mass, dtype=np.float64)
    except Exception:  # trimesh raises for degenerate meshes; the box centre is as good a reference
        pass
    return np.asarray(mesh.bounds, dtype=np.float64).mean(axis=0) if len(mesh.vertices) else np.zeros(3)


def interval_scene(scene: Scene, camera: int, frame: int, s: np.ndarray) -> Scene:
    """A scene whose frames are the instants ``frame + s`` (fractions in [0, 1]) seen by ``camera`` alone."""
    s = np.asarray(s, dtype=np.float64)
    # visibility holds from a frame until the next one (s = 1 is the next frame itself)
    objects = [
        dataclasses.replace(
            o,
            poses=interpolate_poses(o.poses, frame, s, _reference_point(o.mesh)),
            visible=None
            if o.visible is None
            else np.where(s < 1.0, o.visible[frame], o.visible[min(frame + 1, len(o.visible) - 1)]),
        )
        for o in scene.objects
    ]
    cam: Camera = scene.cameras[camera]
    changes = {"poses": interpolate_poses(cam.poses, frame, s, np.zeros(3))}
    if getattr(cam, "K_frames", None) is not None:
        Ka, Kb = cam.K_frames[frame], cam.K_frames[frame + 1]
        changes["K_frames"] = Ka[None] + s[:, None, None] * (Kb - Ka)[None]
    return dataclasses.replace(scene, frames=len(s), objects=objects, cameras=[dataclasses.replace(cam, **changes)])


def adaptive_counts(
    flows: list[np.ndarray | None], valids: list[np.ndarray | None], max_motion: float, cap: int
) -> list[int]:
    """Sub-steps per frame interval so that no pixel moves more than ``max_motion`` px per sub-step.

    ``flows[f]`` is the exact forward flow of frame f (H, W, 2) with its validity mask; the largest
    valid displacement decides (flow is what the exact renderer measures for the pixel's surface point).
    """
    counts = []
    for flow, valid in zip(flows, valids):
        if flow is None or valid is None or not valid.any():
            counts.append(1)
            continue
        peak = float(np.linalg.norm(flow[valid], axis=-1).max())
        counts.append(int(min(cap, max(1, math.ceil(peak / max_motion - 1e-9)))))
    return counts
