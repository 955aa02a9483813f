"""Image-plane helpers shared by the policies: blobs, centroids, coordinates.

Pixel coordinates are (x, y) with x to the right, y down and pixel centres at +0.5 (WorldGen's
convention, docs/FORMAT.md), so a point can be compared with a projected one directly.
"""

from __future__ import annotations

import cv2
import numpy as np


def largest_blob(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a boolean mask (all False if the mask is empty)."""
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n <= 1:
        return np.zeros(mask.shape, dtype=bool)
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    return labels == best


def centroid(mask: np.ndarray) -> np.ndarray | None:
    """Geometric centre (x, y) of a mask's pixels, or None if it has none."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return None
    return np.array([xs.mean() + 0.5, ys.mean() + 0.5])


def image_error(point, shape) -> np.ndarray:
    """(x, y) of a point relative to the image centre, in [-1, 1] (half width / half height)."""
    h, w = shape[:2]
    return (np.asarray(point, dtype=np.float64) - np.array([w / 2, h / 2])) / np.array([w / 2, h / 2])
