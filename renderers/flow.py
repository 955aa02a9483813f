"""Exact optical flow by reprojection, with an occlusion test by ray casting.

Used by :mod:`worldgen.renderers.raycast`. For the surface point ``X`` seen at a pixel centre in
frame ``f``: express ``X`` in its object's local frame (inverse object pose at ``f``), carry it
with the object to frame ``g = f +/- 1`` (object pose at ``g``), project it with the camera at
``g`` and subtract the pixel centre. No small-motion approximation is made anywhere.

The flow is valid where frame ``g`` exists, the moved point ``X'`` lies in front of the camera,
projects inside the image ``[0, W) x [0, H)`` and is the first surface a ray from the camera
centre at ``g`` towards ``X'`` meets (within a relative tolerance of ``OCCLUSION_REL_TOL`` plus
``OCCLUSION_ABS_TOL`` metres).

Objects invisible at g (``SceneObject.visible``) are not in frame g's geometry. A point whose
object is gone at g is carried by the motion of the visible child that continues it (a fragment of
a broken object, chosen by the ray-cast renderer); without one it keeps its own motion and is valid
only where the ray meets a surface *at* ``X'`` (``exact``): another object's surface there makes
the point visible, nothing behind it does.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from worldgen.camera_models import project, rays_to
from worldgen.transforms import invert

OCCLUSION_REL_TOL = 1e-5
OCCLUSION_ABS_TOL = 1e-6  # metres


class RayCaster(Protocol):
    """What the flow code needs of a frame's geometry (see ``raycast._FrameGeometry``)."""

    def cast(self, origin: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hit along each ray: face index (-1 on a miss), float64 ray parameter t, barycentrics."""
        ...


def motion_transforms(object_poses_f: np.ndarray, object_poses_g: np.ndarray) -> np.ndarray:
    """(N, 4, 4) world-to-world transforms carrying each object's points from frame f to frame g.

    ``pose_g @ inv(pose_f)``; the general inverse is used so scaled object poses work too.
    """
    return object_poses_g @ np.linalg.inv(object_poses_f)


def reproject(
    points: np.ndarray,
    object_index: np.ndarray,
    motions: np.ndarray,
    camera_pose_g: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    geometry_g: RayCaster,
    model: str = "pinhole",
    max_angle: float = math.pi,
    exact: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Project world points of frame f into the camera of frame g.

    Args:
        points: (N, 3) float64 world points seen in frame f.
        object_index: (N,) index (into the scene's object list) of the object each point lies on.
        motions: (n_objects, 4, 4) from :func:`motion_transforms`.
        camera_pose_g: camera-to-world pose at frame g.
        K: intrinsics at frame g; ``width``/``height`` the image size.
        model, max_angle: the camera's projection model (:mod:`worldgen.camera_models`).
        geometry_g: the scene's geometry at frame g, for the occlusion test.
        exact: (N,) bool or None: points that are valid only where the first hit is at ``X'`` itself
            (their own object is not in ``geometry_g``), not also where nothing lies in front of it.

    Returns:
        ``uv`` (N, 2) float64 image coordinates in frame g (undefined where not valid) and
        ``valid`` (N,) bool.
    """
    n = len(points)
    uv = np.zeros((n, 2))
    if n == 0:
        return uv, np.zeros(0, dtype=bool)

    world_to_cam = invert(camera_pose_g)
    moved = np.empty_like(points)  # X' in world
    cam = np.empty_like(points)  # X' in the camera frame at g
    order = np.argsort(object_index, kind="stable")  # group the points by object
    bounds = np.flatnonzero(np.diff(object_index[order])) + 1
    for group in np.split(order, bounds):
        M = motions[object_index[group[0]]]
        p = points[group]
        moved[group] = p @ M[:3, :3].T + M[:3, 3]
        C = world_to_cam @ M  # straight from frame-f world to camera g
        cam[group] = p @ C[:3, :3].T + C[:3, 3]
    uv, valid = project(model, K, cam, max_angle)
    uv_v = uv[valid]
    inside = (uv_v[:, 0] >= 0) & (uv_v[:, 0] < width) & (uv_v[:, 1] >= 0) & (uv_v[:, 1] < height)
    valid[np.flatnonzero(valid)[~inside]] = False

    # Occlusion: the first surface along the camera's ray to X' must be X' itself (the ray starts at
    # the camera centre, or on the image plane for an orthographic camera).
    idx = np.flatnonzero(valid)
    if len(idx):
        centre = camera_pose_g[:3, 3]
        if model == "orthographic":
            R = camera_pose_g[:3, :3]
            foot, _ = rays_to(model, cam[idx])
            origins = foot @ R.T + centre
        else:
            origins = centre
        directions = moved[idx] - origins  # unnormalised: X' sits at t == 1
        dist = np.linalg.norm(directions, axis=1)
        face, t, _ = geometry_g.cast(origins, directions)
        threshold = (1.0 - OCCLUSION_REL_TOL) - OCCLUSION_ABS_TOL / dist
        # t is exact (float64) for whatever face Embree found, so a hit on X's own face or on a
        # neighbour of the same object (float32 picking across a shared edge) lands at t ~ 1 and
        # passes. A miss (t = inf) can only be float32 grazing X's own silhouette: nothing occludes.
        valid[idx[t < threshold]] = False
        if exact is not None:
            beyond = (1.0 + OCCLUSION_REL_TOL) + OCCLUSION_ABS_TOL / dist
            valid[idx[exact[idx] & ~(t <= beyond)]] = False
    return uv, valid
