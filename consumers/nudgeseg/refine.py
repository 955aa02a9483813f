"""Mask propagation (warping a hypothesis by the flow) and refinement (Algorithm 1).

Algorithm 1 is printed garbled; this is the reading implemented. The comparison is made on the pixels
where the nudge's flow starts (frame i: the hypotheses before the nudge and the clusters of its flow
share those pixels, so no warping error enters the overlap), and the refined masks are then warped to
frame j; this equals comparing in frame j up to the warp. For each new cluster C:

- a hypothesis H_k overlaps C when |H_k n C| / min(|H_k|, |C|) > tau_H (line 1; the smaller mask
  is the reference so a cluster that caught only part of a moving object still counts);
- an overlapping H_k is the same object as C and becomes H_k u C (line 2, "the union of H and H^",
  3.2.2.2); several overlapping ones were pieces of one object and are merged;
- except when the part of H_k outside C did not follow C's motion: H_k held two objects and the
  nudge moved one, so H_k keeps only the remainder and C is a hypothesis of its own (the
  "max(H^, H) - (H^ n H)" of line 2). "Follows" is tested against C's motion (an affine flow
  fitted to C, extrapolated to the remainder), not against "moved at all": the rim of a pushed object
  that DBSCAN left out (pixels slower than ``tau_move`` near a pivot, noise points) follows it and
  merges, and pixels whose flow is unknown (``valid`` false: hidden in the new frame) are no evidence
  either way. Testing "stayed still" instead made every nudge split the pushed object's own unclustered
  rim off as a phantom hypothesis, which is why verification kept finding splits;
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


def propagate(mask: np.ndarray, flow: np.ndarray, close: int = 3, valid: np.ndarray | None = None) -> np.ndarray:
    """Forward-warp a boolean mask by the flow (each pixel to its rounded target), then close splat holes.

    Pixels where ``valid`` is false have no correspondence in the new frame (hidden there): they are
    dropped rather than left behind on the table as a ghost of the object.
    """
    if valid is not None:
        mask = mask & valid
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


def refine(
    hypotheses: list[np.ndarray],
    clusters: list[np.ndarray],
    tau_h: float = 0.5,
    min_area: int = 12,
    flow: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    follow: float = 0.5,
) -> list[np.ndarray]:
    """Hypotheses updated by one nudge's clusters, all on the same pixels (module docstring).

    ``flow`` (H, W, 2, same pixels): the nudge's flow; with it, a hypothesis whose part outside the
    cluster does not follow the cluster's motion (fewer than ``follow`` of its ``valid`` pixels do) is
    split instead of merged. Without it every overlap merges.
    """
    out = [np.asarray(h, dtype=bool).copy() for h in hypotheses]
    clusters = [np.asarray(c, dtype=bool) for c in clusters]
    for ci, c in enumerate(clusters):
        # pixels of the other clusters are judged by their own cluster, not as a remainder left behind
        others = np.zeros(c.shape, bool)
        for cj, d in enumerate(clusters):
            if cj != ci:
                others |= d
        judged = ~others if valid is None else valid & ~others
        area = int(c.sum())
        same = []
        for k, h in enumerate(out):
            inter = int(np.logical_and(h, c).sum())
            if inter and inter / min(area, int(h.sum())) > tau_h:
                same.append(k)
        for k in range(len(out)):
            out[k] &= ~c
        merged = []
        for k in same:
            rest = _left_behind(out[k], c, flow, judged, min_area, follow)
            if rest is None:
                merged.append(k)
            else:
                out[k] = rest
        if merged:
            out[merged[0]] |= c
            for k in merged[1:]:
                out[merged[0]] |= out[k]
                out[k][:] = False
        else:
            out.append(c.copy())
    return [h for h in out if h.sum() >= min_area]


def rigid_flow(mask: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Least-squares in-plane similarity motion of the flow on ``mask``: (a, b, tx, ty) with
    flow(x, y) = [[a, -b], [b, a]] @ (x, y) + (tx, ty), i.e. a turn about the view axis, a shift and a
    change of scale: how a rigid object sliding and turning on a table moves in a downward view.

    A general affine model would be too free: it explains two touching objects shifted by different
    amounts in the same direction as one stretching object.
    """
    ys, xs = np.nonzero(mask)
    x, y = xs.astype(np.float64), ys.astype(np.float64)
    one, zero = np.ones_like(x), np.zeros_like(x)
    M = np.concatenate([np.column_stack([x, -y, one, zero]), np.column_stack([y, x, zero, one])])
    rhs = np.concatenate([flow[ys, xs, 0], flow[ys, xs, 1]]).astype(np.float64)
    return np.linalg.lstsq(M, rhs, rcond=None)[0]


def affine_flow(mask: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """(3, 2) least-squares affine model of the flow on ``mask``: flow(x, y) ~ [x, y, 1] @ A.

    The looser model, for refinement's "did the remainder move with the cluster at all": a tilting
    object's flow is not a similarity, and a remainder that stayed still misses either model by far.
    """
    ys, xs = np.nonzero(mask)
    X = np.column_stack([xs, ys, np.ones(len(xs))]).astype(np.float64)
    return np.linalg.lstsq(X, flow[ys, xs].astype(np.float64), rcond=None)[0]


def predict_flow(model: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(N, 2) flow of :func:`rigid_flow`'s ``model`` at pixels (xs, ys)."""
    a, b, tx, ty = model
    return np.column_stack([a * xs - b * ys + tx, b * xs + a * ys + ty])


def _left_behind(
    rest: np.ndarray,
    cluster: np.ndarray,
    flow: np.ndarray | None,
    valid: np.ndarray | None,
    min_area: int,
    follow: float,
) -> np.ndarray | None:
    """None when the part of a hypothesis outside ``cluster`` moved with it (the same object), else what
    stays of the hypothesis: the remainder opened by a 3x3 square, since the one- or two-pixel rim a
    mask had over the table is the mask's error, not an object left behind (empty masks are dropped).

    A remainder pixel follows the cluster when its flow is within max(1 px, half the predicted
    displacement) of the cluster's affine motion extrapolated there. Fewer than ``min_area`` known
    pixels are no evidence (it follows).
    """
    if flow is None:
        return None
    known = rest if valid is None else rest & valid
    if known.sum() < min_area or cluster.sum() < 3:
        return None
    ys, xs = np.nonzero(known)
    pred = np.column_stack([xs, ys, np.ones(len(xs))]) @ affine_flow(cluster, flow)
    err = np.linalg.norm(flow[ys, xs] - pred, axis=1)
    ok = err <= np.maximum(1.0, 0.5 * np.linalg.norm(pred, axis=1))
    if float(ok.mean()) >= follow:
        return None
    return cv2.morphologyEx(rest.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)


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
