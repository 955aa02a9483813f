"""Mask propagation (warping a hypothesis by the flow) and refinement (Algorithm 1).

Algorithm 1 is printed garbled; this is the reading implemented. The comparison is made on the pixels
where the nudge's flow starts (frame i: the hypotheses before the nudge and the clusters of its flow
share those pixels, so no warping error enters the overlap), and the refined masks are then warped to
frame j; this equals comparing in frame j up to the warp. For each new cluster C:

- a hypothesis H_k overlaps C when |H_k n C| / min(|H_k|, |C|) > tau_H (line 1; the smaller mask
  is the reference so a cluster that caught only part of a moving object still counts);
- an overlapping H_k is the same object as C and becomes H_k u C (line 2, "the union of H and H^",
  3.2.2.2); several overlapping ones were pieces of one object and are merged;
- except when the part of H_k outside C stayed still in this flow: H_k held two objects and the
  nudge moved one, so H_k keeps only that still remainder and C is a hypothesis of its own (the
  "max(H^, H) - (H^ n H)" of line 2);
- a C that overlaps nothing is a new object (line 4).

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


def refine(hypotheses: list[np.ndarray], clusters: list[np.ndarray], tau_h: float = 0.5, min_area: int = 12,
           moving: np.ndarray | None = None, still: float = 0.2) -> list[np.ndarray]:
    """Hypotheses updated by one nudge's clusters, all on the same pixels (module docstring).

    ``moving`` (bool, same pixels): where the nudge's flow moved; with it, a hypothesis whose part
    outside the cluster stayed still (moving fraction < ``still``) is split instead of merged.
    """
    out = [np.asarray(h, dtype=bool).copy() for h in hypotheses]
    for c in clusters:
        c = np.asarray(c, dtype=bool)
        area = int(c.sum())
        same = []
        for k, h in enumerate(out):
            inter = int(np.logical_and(h, c).sum())
            if inter and inter / min(area, int(h.sum())) > tau_h:
                same.append(k)
        for k in range(len(out)):
            out[k] &= ~c
        merged = [k for k in same if not _still_rest(out[k], moving, min_area, still)]
        if merged:
            out[merged[0]] |= c
            for k in merged[1:]:
                out[merged[0]] |= out[k]
                out[k][:] = False
        else:
            out.append(c.copy())
    return [h for h in out if h.sum() >= min_area]


def _still_rest(rest: np.ndarray, moving: np.ndarray | None, min_area: int, still: float) -> bool:
    """Whether the part of a hypothesis the cluster did not cover is an object of its own that stayed still."""
    if moving is None or rest.sum() < min_area:
        return False
    return float(moving[rest].mean()) < still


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
