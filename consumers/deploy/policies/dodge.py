"""Dodging a dynamic obstacle (thesis 2.3.3): detect it, predict its image-plane path, move across it.

Detection: a thrown obstacle is where the flow uncertainty (or any obstacle score) is high;
``obstacle_mask`` thresholds it (Otsu by default), opens the mask with a ``open_px`` square to drop
speckle and keeps the largest blob. Prediction: the obstacle's centroids over the last frames (three
in the thesis) give a least-squares image velocity. Dodge: move perpendicular to that velocity, on
the side of the predicted path where the image centre (the robot) lies, i.e. away from the path; if
the path passes exactly through the centre, to the right of the motion (x right, y down: ``(-vy, vx)``).
"""

from __future__ import annotations

import cv2
import numpy as np
from skimage.filters import threshold_otsu

from .regions import largest_blob


def obstacle_mask(score: np.ndarray, threshold: float | None = None, open_px: int = 3) -> np.ndarray:
    s = np.asarray(score, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError(f"obstacle score: expected an HxW map, got shape {s.shape}")
    finite = np.isfinite(s)
    if threshold is None:
        if not finite.any() or np.ptp(s[finite]) == 0:
            return np.zeros(s.shape, dtype=bool)
        threshold = float(threshold_otsu(s[finite]))
    m = (finite & (s > threshold)).astype(np.uint8)
    if open_px > 1:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((open_px, open_px), np.uint8))
    return largest_blob(m.astype(bool))


def image_velocity(centroids) -> np.ndarray:
    """Least-squares (vx, vy) in pixels per frame from >= 2 consecutive centroids."""
    c = np.asarray(centroids, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 2:
        raise ValueError(f"dodge: need >= 2 centroids (x, y), got shape {c.shape}")
    t = np.arange(len(c), dtype=np.float64)
    t -= t.mean()
    return (t[:, None] * (c - c.mean(axis=0))).sum(axis=0) / (t * t).sum()


def dodge_direction(centroids, image_shape) -> np.ndarray:
    """Unit (x, y) image direction to move in, perpendicular to the obstacle's predicted path."""
    c = np.asarray(centroids, dtype=np.float64)
    v = image_velocity(c)
    speed = float(np.linalg.norm(v))
    if speed == 0:
        raise ValueError("dodge: the obstacle does not move in the image; no path to dodge")
    perp = np.array([-v[1], v[0]]) / speed
    h, w = image_shape[:2]
    to_centre = np.array([w / 2, h / 2]) - c[-1]
    side = float(np.dot(perp, to_centre))
    return -perp if side < 0 else perp


def dodge_sticks(direction, strength: float = 1.0) -> np.ndarray:
    """Sticks for a copter facing the camera's way: image x -> roll, image -y -> throttle."""
    d = np.asarray(direction, dtype=np.float64) * strength
    return np.clip(np.array([d[0], 0.0, -d[1], 0.0]), -1, 1)
