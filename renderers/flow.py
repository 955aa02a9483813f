"""Exact optical flow by reprojection, with an occlusion test by ray casting.

Used by :mod:`worldgen.renderers.raycast`. For the surface point ``X`` seen at a pixel centre in
frame ``f``: express ``X`` in its object's local frame (inverse object pose at ``f``), carry it
with the object to frame ``g = f +/- 1`` (object pose at ``g``), project it with the camera at
``g`` and subtract the pixel centre. No small-motion approximation is made anywhere; all of it is
float64.

The flow is valid where frame ``g`` exists, the moved point ``X'`` lies in front of the camera,
projects inside the image ``[0, W) x [0, H)`` and is the first surface a ray from the camera
centre at ``g`` towards ``X'`` meets: nothing lies before ray parameter
``1 - EXACT_OCCLUSION_REL_TOL - EXACT_OCCLUSION_ABS_TOL / |X' - C_g|`` (``X'`` sits at 1). The ray
is cast only up to that parameter (Embree stops there, which halves the cost of the cast), and the
parameter of whatever it meets before is then recomputed exactly in float64 on that triangle: a
float32 hit on ``X'``'s own surface (grazing rays) lands back at ~1 and does not occlude.

Objects invisible at g (``SceneObject.visible``) are not in frame g's geometry. A point whose
object is gone at g is carried by the motion of the visible child that continues it (a fragment of
a broken object, chosen by the ray-cast renderer); without one it keeps its own motion and is valid
only where the ray meets a surface *at* ``X'`` (``exact``: first hit within the tolerance on either
side): another object's surface there makes the point visible, nothing behind it does.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from worldgen.camera_models import project, rays_to
from worldgen.renderers.common import gather

EXACT_OCCLUSION_REL_TOL = 1e-5  # exact geometry: float64 surface points, float64 ray parameters
EXACT_OCCLUSION_ABS_TOL = 1e-6  # metres


class RayCaster(Protocol):
    """What the flow code needs of a frame's geometry (see ``raycast._FrameGeometry``)."""

    def first_hit(
        self, origin: np.ndarray, directions: np.ndarray, tfar: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """First surface before ``tfar`` along each ray (origin (3,) or (3, N), directions (3, N)): face
        (-1 on a miss) and its exact float64 ray parameter t (inf on a miss)."""
        ...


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
    still: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Project world points of frame f into the camera of frame g.

    Args:
        points: (3, N) float64 world points seen in frame f (component-first).
        object_index: (N,) index (into the scene's object list) of the object each point lies on.
        motions: (n_objects, 4, 4) from :func:`worldgen.renderers.common.motion_transforms`.
        camera_pose_g: rigid camera-to-world pose at frame g.
        K: intrinsics at frame g; ``width``/``height`` the image size.
        model, max_angle: the camera's projection model (:mod:`worldgen.camera_models`).
        geometry_g: the scene's geometry at frame g, for the occlusion test.
        exact: (N,) bool or None: points that are valid only where the first hit is at ``X'`` itself
            (their own object is not in ``geometry_g``), not also where nothing lies in front of it.
        still: (n_objects,) bool or None: objects whose motion is exactly the identity (their points
            are not transformed at all).

    Returns:
        ``uv`` (N, 2) float64 image coordinates in frame g (undefined where not valid) and
        ``valid`` (N,) bool.
    """
    n = points.shape[1]
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=bool)

    moved = points.copy()  # X' in world
    for k in np.flatnonzero(~still) if still is not None else range(len(motions)):
        group = np.flatnonzero(object_index == k)
        if len(group):
            M = motions[k]
            transformed = M[:3, :3] @ gather(points, group) + M[:3, 3:]
            for row, values in zip(moved, transformed):
                row[group] = values
    R, centre = camera_pose_g[:3, :3], camera_pose_g[:3, 3]
    offset = moved - centre[:, None]  # the occlusion ray of a central camera, X' at t == 1
    cam = R.T @ offset  # camera frame at g
    uv, valid = project(model, K, cam.T, max_angle)
    u, v = uv[:, 0], uv[:, 1]
    valid &= (u >= 0) & (u < width) & (v >= 0) & (v < height)

    # Occlusion: the first surface along the camera's ray to X' must be X' itself (the ray starts at
    # the camera centre, or on the image plane for an orthographic camera).
    idx = np.flatnonzero(valid)
    if len(idx):
        if model == "orthographic":
            foot, _ = rays_to(model, gather(cam, idx).T)
            origins = R @ foot.T + centre[:, None]
            directions = gather(moved, idx) - origins
        else:
            origins, directions = centre, gather(offset, idx)
        dist = np.sqrt(np.einsum("ij,ij->j", directions, directions))
        threshold = (1.0 - EXACT_OCCLUSION_REL_TOL) - EXACT_OCCLUSION_ABS_TOL / dist
        _, t = geometry_g.first_hit(origins, directions, threshold)
        # t is exact (float64) for whatever face Embree found before the threshold, so a float32 hit on
        # X's own face or on a neighbour of the same object lands back at t ~ 1 and passes.
        occluded = t < threshold
        valid[idx[occluded]] = False
        if exact is not None and exact[idx].any():
            e = np.flatnonzero(exact[idx] & ~occluded)
            beyond = (1.0 + EXACT_OCCLUSION_REL_TOL) + EXACT_OCCLUSION_ABS_TOL / dist[e]
            o = origins if origins.ndim == 1 else gather(origins, e)
            _, t_e = geometry_g.first_hit(o, gather(directions, e), 2.0 * beyond - threshold[e])  # float32 margin
            valid[idx[e[~((t_e >= threshold[e]) & (t_e <= beyond))]]] = False
    return uv, valid
