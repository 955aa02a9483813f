"""Interactive step: DBSCAN on [x, y, M, A] with the thesis's three pairwise criteria (eqs. 3.2-3.4).

Two pixels X, Y are neighbours when ||X - Y|| <= tau_d (image distance, eq. 3.2), |M_X - M_Y| < tau_m
(flow magnitude; eq. 3.3 is printed without the absolute value, which would make the relation
asymmetric and DBSCAN ill-defined, so it is read as an absolute difference) and the wrapped angle
distance min(|A_X - A_Y|, 2 pi - |A_X - A_Y|) <= tau_a (eq. 3.4). No single metric on the 4-vector
expresses three separate thresholds, so the neighbourhood graph is built explicitly (a radius graph in
the image plane, pruned by the other two criteria) and given to scikit-learn's DBSCAN as a sparse
precomputed distance matrix. Only moving pixels (M > tau_move) take part: a static pixel has no
direction, and the still part of the scene carries no segmentation cue. Noise points are dropped.

An addition to the thesis: touching clusters whose flows one rigid motion explains are merged
(:func:`merge_rigid`). A pushed object that also turns has flow angles that sweep round its pivot and
magnitudes that fall to zero there; DBSCAN's pairwise criteria then cut it into pieces, and each piece
looked to the verification step like a split.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sp
from sklearn.cluster import DBSCAN
from sklearn.neighbors import radius_neighbors_graph


@dataclass(frozen=True)
class ClusterParams:
    tau_d: float = 2.0  # pixels (eq. 3.2); with min_samples this is the density scale
    tau_m: float = 1.0  # pixels of flow magnitude (eq. 3.3)
    tau_a: float = float(np.radians(25.0))  # radians (eq. 3.4)
    min_samples: int = 5  # DBSCAN core-point neighbourhood size (the point itself included)
    tau_move: float = 0.5  # pixels: slower pixels are treated as still
    min_area: int = 12  # pixels: smaller clusters are dropped as noise


def angle_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Wrapped distance between angles in radians, in [0, pi] (eq. 3.4)."""
    d = np.abs(np.mod(a, 2 * np.pi) - np.mod(b, 2 * np.pi))
    return np.minimum(d, 2 * np.pi - d)


def neighbour_graph(xy: np.ndarray, mag: np.ndarray, ang: np.ndarray, p: ClusterParams) -> sp.csr_matrix:
    """Sparse (N, N) matrix whose stored entries are exactly the neighbour pairs (the point itself included)."""
    g = radius_neighbors_graph(xy, p.tau_d, mode="distance", include_self=True).tocoo()
    keep = (np.abs(mag[g.row] - mag[g.col]) < p.tau_m) & (angle_distance(ang[g.row], ang[g.col]) <= p.tau_a)
    # stored zeros are not neighbours to scikit-learn: shift every kept distance by a hair
    data = np.minimum(g.data[keep] + 1e-9, p.tau_d)
    return sp.csr_matrix((data, (g.row[keep], g.col[keep])), shape=g.shape)


def cluster_points(xy: np.ndarray, flow: np.ndarray, p: ClusterParams = ClusterParams()) -> np.ndarray:
    """DBSCAN labels (-1 noise, else 0..K-1) of points ``xy`` (N, 2) with flow vectors ``flow`` (N, 2)."""
    if len(xy) == 0:
        return np.zeros(0, dtype=np.int64)
    mag = np.hypot(flow[:, 0], flow[:, 1])
    ang = np.arctan2(flow[:, 1], flow[:, 0])
    graph = neighbour_graph(np.asarray(xy, dtype=np.float64), mag, ang, p)
    return DBSCAN(eps=p.tau_d, min_samples=p.min_samples, metric="precomputed").fit_predict(graph)


def cluster_flow(
    flow: np.ndarray, p: ClusterParams = ClusterParams(), region: np.ndarray | None = None
) -> list[np.ndarray]:
    """Masks (H, W bool) of the rigid-motion clusters of a flow field, largest first.

    Pixels take part when they move faster than ``tau_move`` (and lie in ``region`` when given).
    """
    mag = np.hypot(flow[..., 0], flow[..., 1])
    moving = mag > p.tau_move
    if region is not None:
        moving &= region
    ys, xs = np.nonzero(moving)
    labels = cluster_points(np.column_stack([xs, ys]).astype(np.float64), flow[ys, xs], p)
    masks = []
    for k in range(labels.max(initial=-1) + 1):
        sel = labels == k
        if sel.sum() >= p.min_area:
            m = np.zeros(mag.shape, dtype=bool)
            m[ys[sel], xs[sel]] = True
            masks.append(m)
    return merge_rigid(sorted(masks, key=lambda m: -int(m.sum())), flow)


def _explained(model: np.ndarray, mask: np.ndarray, flow: np.ndarray, follow: float) -> bool:
    """Whether the rigid motion ``model`` predicts the flow of at least ``follow`` of ``mask``'s pixels."""
    from .refine import predict_flow

    ys, xs = np.nonzero(mask)
    pred = predict_flow(model, xs.astype(np.float64), ys.astype(np.float64))
    err = np.linalg.norm(flow[ys, xs] - pred, axis=1)
    return float((err <= np.maximum(0.5, 0.35 * np.linalg.norm(pred, axis=1))).mean()) >= follow


def merge_rigid(masks: list[np.ndarray], flow: np.ndarray, follow: float = 0.8) -> list[np.ndarray]:
    """Merge touching clusters while one rigid motion (``refine.rigid_flow``), fitted to the pair,
    explains both (largest first).

    The tolerance (max(0.5 px, 35 % of the displacement), for 80 % of each cluster's pixels) is tighter
    than refinement's: two objects pushed apart move differently by much more, whereas the pieces of one
    turning object agree to within the model's error.
    """
    from .refine import rigid_flow

    out = [m.copy() for m in masks]
    kernel = np.ones((3, 3), np.uint8)
    changed = True
    while changed and len(out) > 1:
        changed = False
        for i in range(len(out)):
            grown = cv2.dilate(out[i].astype(np.uint8), kernel).astype(bool)
            for j in range(i + 1, len(out)):
                if not (grown & out[j]).any():
                    continue
                both = out[i] | out[j]
                model = rigid_flow(both, flow)
                if _explained(model, out[i], flow, follow) and _explained(model, out[j], flow, follow):
                    out[i] = both
                    del out[j]
                    changed = True
                    break
            if changed:
                break
    return sorted(out, key=lambda m: -int(m.sum()))
