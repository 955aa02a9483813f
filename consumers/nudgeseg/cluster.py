"""Interactive step: DBSCAN on [x, y, M, A] with the thesis's three pairwise criteria (eqs. 3.2-3.4).

Two pixels X, Y are neighbours when ||X - Y|| <= tau_d (image distance, eq. 3.2), |M_X - M_Y| < tau_m
(flow magnitude; eq. 3.3 is printed without the absolute value, which would make the relation
asymmetric and DBSCAN ill-defined, so it is read as an absolute difference) and the wrapped angle
distance min(|A_X - A_Y|, 2 pi - |A_X - A_Y|) <= tau_a (eq. 3.4). No single metric on the 4-vector
expresses three separate thresholds, so the neighbourhood graph is built explicitly (a radius graph in
the image plane, pruned by the other two criteria) and given to scikit-learn's DBSCAN as a sparse
precomputed distance matrix. Only moving pixels (M > tau_move) take part: a static pixel has no
direction, and the still part of the scene carries no segmentation cue. Noise points are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def cluster_flow(flow: np.ndarray, p: ClusterParams = ClusterParams(), region: np.ndarray | None = None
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
    return sorted(masks, key=lambda m: -int(m.sum()))
