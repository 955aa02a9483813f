"""Disparity ground truth of a rectified stereo pair (see :mod:`worldgen.sensors.rig` for the geometry).

Both cameras share K and orientation and the right one sits ``baseline`` metres along the left one's
+x axis, so a surface point at depth Z projects with the same v and ``u_left - u_right = fx * b / Z``.
Each camera's disparity is that quantity at its own pixels: a left pixel at u matches the right image at
``u - d``, a right pixel at u matches the left image at ``u + d``. No surface (Z = +inf) gives 0.
"""

from __future__ import annotations

import numpy as np


def disparity(depth: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    """(H, W) float32 disparity in pixels from (H, W) depth in metres."""
    depth = np.asarray(depth, dtype=np.float64)
    with np.errstate(divide="ignore"):
        d = np.where(np.isfinite(depth) & (depth > 0), fx * baseline / depth, 0.0)
    return d.astype(np.float32)
