"""Exact flow converges to the thesis's rigid-motion flow equation (2.8) in the small-motion limit.

Eq. 2.8 (normalised coordinates x = (u - cx)/f, y = (v - cy)/f, camera velocity V, angular
velocity Omega, both in the camera frame, static scene):
    x' = (x Vz - Vx)/Z + xy wx - (1 + x^2) wy + y wz
    y' = (y Vz - Vy)/Z + (1 + y^2) wx - xy wy - x wz
The renderer's flow is exact reprojection, so its difference from eq. 2.8 must shrink with the
square of the motion: halving the motion quarters the error.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from worldgen.renderers.raycast import RaycastRenderer
from worldgen.scene import Camera, Material, Scene, SceneObject
from worldgen.transforms import pose_matrix

W, H, F = 64, 48, 60.0
V = np.array([0.3, -0.2, 0.5])  # m per frame, camera frame
OMEGA = np.array([0.02, -0.03, 0.04])  # rad per frame, camera frame


def _scene(eps: float) -> Scene:
    plane = trimesh.Trimesh([[-20, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0]], [[0, 1, 2], [0, 2, 3]])
    tilt = pose_matrix([0, 0, 4.0], Rotation.from_euler("xy", [25, -15], degrees=True))
    wall = SceneObject("wall", plane, np.stack([tilt, tilt]), 1, 1, Material("m"))
    c0 = np.eye(4)
    step = pose_matrix(eps * V, Rotation.from_rotvec(eps * OMEGA))
    K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
    cam = Camera("cam0", W, H, K, np.stack([c0, c0 @ step]))
    return Scene(0, 0, 24.0, 2, [wall], [cam], class_names=["background", "wall"])


def _eq_2_8(depth: np.ndarray, eps: float) -> np.ndarray:
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    x, y = (jj - W / 2) / F, (ii - H / 2) / F
    vx, vy, vz = eps * V
    wx, wy, wz = eps * OMEGA
    u = (x * vz - vx) / depth + x * y * wx - (1 + x**2) * wy + y * wz
    v = (y * vz - vy) / depth + (1 + y**2) * wx - x * y * wy - x * wz
    return np.stack([u, v], -1) * F


def test_exact_flow_has_eq_2_8_as_small_motion_limit():
    errors = []
    for eps in (0.02, 0.01, 0.005):
        out = RaycastRenderer().render(_scene(eps), 0, {"depth", "flow_fw"})[0]
        valid = out["flow_fw_valid"]
        assert valid.mean() > 0.9
        diff = np.linalg.norm(out["flow_fw"] - _eq_2_8(out["depth"].astype(np.float64), eps), axis=-1)[valid]
        magnitude = np.linalg.norm(out["flow_fw"], axis=-1)[valid].mean()
        errors.append(diff.max())
        assert diff.max() < 0.05 * magnitude  # first order agrees
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(3.5 < r < 4.5 for r in ratios), (errors, ratios)  # the remainder is second order
