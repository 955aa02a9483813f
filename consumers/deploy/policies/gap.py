"""Flying through an unknown gap: the safe point of eq. 5.12 (thesis 5.3.2.2, after GapFlyt).

The depth map of a wall with openings is bimodal: ``split_gap`` separates it at Otsu's threshold
(or a given one), takes the largest far blob, holes filled, as the background ``B`` (inside the
contour C of the largest gap) and every other valid pixel as the foreground ``F`` (outside C). The
safe point is the median of the larger of the two masks (``M`` the per-axis median):

    x_s = M(F) if |F| >= |B| else M(B).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_fill_holes
from skimage.filters import threshold_otsu

from .regions import largest_blob


def split_gap(depth: np.ndarray, threshold: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(foreground F, background B) masks of a depth map; B is the largest gap."""
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth: expected an HxW map, got shape {d.shape}")
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        raise ValueError("depth: no valid pixel")
    if threshold is None:
        threshold = float(threshold_otsu(d[valid])) if np.ptp(d[valid]) > 0 else float(d[valid].max())
    background = binary_fill_holes(largest_blob(valid & (d > threshold))) & valid
    return valid & ~background, background


def safe_point(foreground: np.ndarray, background: np.ndarray) -> np.ndarray:
    """Eq. 5.12: (x, y) in pixels (centres at +0.5)."""
    f, b = np.asarray(foreground, dtype=bool), np.asarray(background, dtype=bool)
    mask = f if f.sum() >= b.sum() else b
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        raise ValueError("gap: both masks are empty")
    return np.array([np.median(xs) + 0.5, np.median(ys) + 0.5])
