"""Camera projection models: pixel centres to camera-frame rays, and camera-frame points to pixels.

Every model reads its intrinsics from the same 3x3 ``K`` (fx, fy, cx, cy in pixels), in the
OpenCV camera frame (x right, y down, z forward). With ``a = (u - cx) / fx`` and
``b = (v - cy) / fy`` (normalised image coordinates):

- ``pinhole``: ``u = fx·x/z + cx``; ray ``(a, b, 1)`` from the centre.
- ``orthographic``: ``u = fx·x + cx`` with fx in pixels per metre (1/fx metres per pixel); rays are
  parallel to +z from per-pixel origins ``(a, b, 0)`` on the image plane z = 0.
- ``fisheye_equidistant``: ``r = θ``; ``fisheye_equisolid``: ``r = 2·sin(θ/2)``; where θ is the
  angle from the optical axis, ``r = hypot(a, b)`` and the azimuth is ``atan2(b, a) = atan2(y, x)``.
  Pixels with θ > ``max_angle`` (the half field of view) see nothing.
- ``equirectangular``: ``a`` = longitude ``atan2(x, z)``, ``b`` = latitude ``atan2(y, hypot(x, z))``
  (positive downwards, as v); a full 360x180 panorama has fx = W/(2π), fy = H/π, (cx, cy) = (W/2, H/2).

Depth: for pinhole and orthographic cameras it is camera-frame z; for the central wide-angle models
(fisheye, equirectangular), whose field of view can reach behind the camera, it is the distance
from the camera centre (see :func:`depth_of`). Blender's Z pass follows the same rule.
"""

from __future__ import annotations

import math

import numpy as np

MODELS = ("pinhole", "orthographic", "fisheye_equidistant", "fisheye_equisolid", "equirectangular")
FISHEYE = ("fisheye_equidistant", "fisheye_equisolid")
RANGE_DEPTH = (*FISHEYE, "equirectangular")  # models whose depth is the distance from the centre


def check_model(model: str) -> None:
    if model not in MODELS:
        raise ValueError(f"unknown camera model {model!r}; known: {', '.join(MODELS)}")


def pixel_centres(width: int, height: int) -> np.ndarray:
    """(H*W, 2) image coordinates (j + 0.5, i + 0.5) of the pixel centres, row-major."""
    jj, ii = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return np.stack([jj.ravel(), ii.ravel()], axis=1)


def _normalised(K: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1]


def unproject(
    model: str, K: np.ndarray, uv: np.ndarray, max_angle: float = math.pi
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame rays through image points ``uv`` (N, 2).

    Returns ``origins`` (N, 3), ``directions`` (N, 3) and ``valid`` (N,) bool (False where the model
    sees nothing, e.g. outside a fisheye's image circle). Pinhole directions have z = 1 (so the ray
    parameter is depth); orthographic directions are +z (ray parameter is depth too); the wide-angle
    models give unit directions (ray parameter is distance).
    """
    check_model(model)
    K = np.asarray(K, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    n = len(uv)
    if model == "pinhole" and K[0, 1] != 0.0:  # a skewed K: the general inverse
        d = np.concatenate([uv, np.ones((n, 1))], axis=1) @ np.linalg.inv(K).T
        return np.zeros((n, 3)), d, np.ones(n, dtype=bool)
    a, b = _normalised(K, uv)
    origins = np.zeros((n, 3))
    valid = np.ones(n, dtype=bool)
    if model == "pinhole":
        return origins, np.stack([a, b, np.ones(n)], axis=1), valid
    if model == "orthographic":
        origins[:, 0], origins[:, 1] = a, b
        return origins, np.tile([0.0, 0.0, 1.0], (n, 1)), valid
    if model == "equirectangular":
        lon, lat = a, b
        valid = (np.abs(lon) <= math.pi) & (np.abs(lat) <= math.pi / 2)
        d = np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], axis=1)
        return origins, d, valid
    r = np.hypot(a, b)
    if model == "fisheye_equidistant":
        theta = r
    else:  # equisolid: r = 2 sin(theta / 2), defined for r <= 2
        valid &= r <= 2.0
        theta = 2.0 * np.arcsin(np.clip(r / 2.0, 0.0, 1.0))
    valid &= theta <= max_angle
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(r > 0, np.sin(theta) / r, 1.0)
    d = np.stack([a * s, b * s, np.cos(theta)], axis=1)
    return origins, d, valid


def project(model: str, K: np.ndarray, points: np.ndarray, max_angle: float = math.pi) -> tuple[np.ndarray, np.ndarray]:
    """Image coordinates (N, 2) of camera-frame points (N, 3), and where they are visible to the model.

    ``valid`` is False behind a pinhole or orthographic camera (z <= 0), outside a fisheye's
    ``max_angle``, and at the camera centre of the central models; uv is 0 there. Visibility does
    not include the image bounds (the caller knows the size).
    """
    check_model(model)
    K = np.asarray(K, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    x, y, z = p.T
    n = len(p)
    uv = np.zeros((n, 2))
    if model == "pinhole":
        valid = z > 0
        q = K @ p.T  # (3, N): whole rows, no gathers (this is on the hot path of exact flow)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv[:, 0] = np.where(valid, q[0] / q[2], 0.0)
            uv[:, 1] = np.where(valid, q[1] / q[2], 0.0)
        return uv, valid
    if model == "orthographic":
        valid = z > 0
        a, b = x, y
    elif model == "equirectangular":
        rho = np.hypot(x, z)
        valid = (rho > 0) | (y != 0)
        a, b = np.arctan2(x, z), np.arctan2(y, rho)
    else:
        rxy = np.hypot(x, y)
        theta = np.arctan2(rxy, z)
        valid = ((rxy > 0) | (z > 0)) & (theta <= max_angle)
        r = theta if model == "fisheye_equidistant" else 2.0 * np.sin(theta / 2.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(rxy > 0, r / rxy, 0.0)
        a, b = x * scale, y * scale
    uv[:, 0] = K[0, 0] * a + K[0, 1] * b + K[0, 2]
    uv[:, 1] = K[1, 1] * b + K[1, 2]
    uv[~valid] = 0.0
    return uv, valid


def depth_of(model: str, points: np.ndarray) -> np.ndarray:
    """The depth modality of camera-frame points: z (pinhole, orthographic) or distance (wide-angle)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return np.linalg.norm(p, axis=1) if model in RANGE_DEPTH else p[:, 2].copy()


def points_at_depth(
    model: str, K: np.ndarray, uv: np.ndarray, depth: np.ndarray, max_angle: float = math.pi
) -> np.ndarray:
    """Camera-frame points seen at pixels ``uv`` with the given depth modality: the inverse of :func:`depth_of`."""
    o, d, _ = unproject(model, K, uv, max_angle)
    z = np.asarray(depth, dtype=np.float64).reshape(-1)
    if model in RANGE_DEPTH:
        return o + d * (z / np.linalg.norm(d, axis=1))[:, None]
    return o + d * ((z - o[:, 2]) / d[:, 2])[:, None]


def rays_to(model: str, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame rays (origins, directions) that reach each point at ray parameter 1.

    The occlusion test of flow casts these: from the centre for central models, from the point's
    foot on the image plane (x, y, 0) for an orthographic camera.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    origins = np.zeros_like(p)
    if model == "orthographic":
        origins[:, :2] = p[:, :2]
        return origins, p - origins
    return origins, p.copy()


def full_panorama_K(width: int, height: int) -> np.ndarray:
    """K of an equirectangular camera covering 360° x 180°."""
    return np.array([[width / (2 * math.pi), 0.0, width / 2], [0.0, height / math.pi, height / 2], [0.0, 0.0, 1.0]])


def fisheye_K(model: str, width: int, height: int, fov: float) -> np.ndarray:
    """K of a fisheye whose image circle of full angle ``fov`` (radians) spans the image width."""
    half = fov / 2
    r = half if model == "fisheye_equidistant" else 2.0 * math.sin(half / 2)
    f = (width / 2) / r
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])
