"""Mask propagation (warping a hypothesis by the flow) and refinement (Algorithm 1).

Algorithm 1 is printed garbled; this is the reading implemented, for each new cluster C of frame j
against the propagated hypotheses H^_k (frame i warped into j):

- if the best-overlapping H^_k has IoU(H^_k, C) > tau_H, C and H^_k are the same object: the
  updated mask is their union (as 3.2.2.2 says) and C's pixels leave every other mask;
- otherwise C is a new object: it becomes a new hypothesis, and its pixels leave every propagated
  mask. This is also how a hypothesis that held two objects is split when a later nudge moves only
  one of them: the moved part is a new cluster and the remainder, H^_k minus C, stays as its own mask
  (the "max(H^, H) - (H^ intersection H)" of line 2).

The most recent motion wins every conflict, so the masks stay disjoint. Masks smaller than
``min_area`` pixels are dropped.
"""

from __future__ import annotations

import cv2
import numpy as np


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return 0.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def propagate(mask: np.ndarray, flow: np.ndarray, close: int = 3) -> np.ndarray:
    """Forward-warp a boolean mask by the flow (each pixel to its rounded target), then close splat holes."""
    ys, xs = np.nonzero(mask)
    h, w = mask.shape
    tx = np.floor(xs + 0.5 + flow[ys, xs, 0]).astype(np.int64)
    ty = np.floor(ys + 0.5 + flow[ys, xs, 1]).astype(np.int64)
    ok = (tx >= 0) & (tx < w) & (ty >= 0) & (ty < h)
    out = np.zeros_like(mask, dtype=bool)
    out[ty[ok], tx[ok]] = True
    if close > 1 and out.any():
        k = np.ones((close, close), np.uint8)
        out = cv2.morphologyEx(out.astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)
    return out


def refine(propagated: list[np.ndarray], clusters: list[np.ndarray], tau_h: float = 0.5,
           min_area: int = 12) -> list[np.ndarray]:
    """Updated hypotheses of frame j from the propagated ones and frame j's new clusters (module docstring)."""
    out = [np.asarray(h, dtype=bool).copy() for h in propagated]
    for c in clusters:
        c = np.asarray(c, dtype=bool)
        scores = [iou(h, c) for h in out]
        best = int(np.argmax(scores)) if scores else -1
        for k in range(len(out)):
            out[k] &= ~c
        if best >= 0 and scores[best] > tau_h:
            out[best] |= c
        else:
            out.append(c.copy())
    return [h for h in out if h.sum() >= min_area]


def labels(hypotheses: list[np.ndarray], shape) -> np.ndarray:
    """Label image (0 = no object, k + 1 = hypothesis k; later masks win overlaps)."""
    out = np.zeros(shape, dtype=np.int32)
    for k, h in enumerate(hypotheses):
        out[h] = k + 1
    return out


def mean_iou(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    """Mean IoU of two hypothesis sets under their best one-to-one matching (unmatched count as 0)."""
    from scipy.optimize import linear_sum_assignment

    if not a and not b:
        return 1.0
    if not a or not b:
        return 0.0
    m = np.array([[iou(x, y) for y in b] for x in a])
    r, c = linear_sum_assignment(-m)
    return float(m[r, c].sum() / max(len(a), len(b)))
