"""Where to nudge: the first nudge from the active step (eq. 3.1) and the kappa policy (eq. 3.5).

First nudge. rho (the flow's uncertainty between two camera views) is thresholded and cleaned by an
opening then a closing; its connected components are the blobs O_k of the pile. The blob with the
highest mean rho is chosen and the nudge point N_1 is a vertex of its convex hull C(O_k). The text says
"closest point to the centroid" but eq. 3.1 is an argmax; the default follows the formula
(``first_point="farthest"``): the farthest hull vertex is an extremity of the pile, where one object
lies alone and the push moves it inwards without disturbing many others, whereas the hull point
nearest the centroid is usually on an edge between vertices, i.e. empty table in a concave pile.
``first_point="closest"`` selects the text's reading. The push goes from N_1 towards the blob's centroid.

Kappa policy. For every cluster of the latest hypothesis the 2x2 covariance of its flow (eq. 3.5) gives
eigenvalues lambda_min <= lambda_max and kappa = |lambda_max| / |lambda_min|. The cluster with the
second-largest kappa (kappa_*) is nudged along v_min, the eigenvector of lambda_min; if kappa_* <= tau
(or only one cluster moved) the one with the largest kappa is nudged instead. v_min is an axis; its
sign is chosen to point away from the pile's centre, so a nudge separates objects rather than
packing them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Nudge:
    point: tuple[float, float]  # (u, v) pixel coordinates
    direction: tuple[float, float]  # unit image direction
    length: float  # pixels
    target: int | None = None  # hypothesis index it was aimed at (None: the first nudge / an unexplained region)
    reason: str = ""

    def action(self) -> dict:
        return {"kind": "nudge", "point": self.point, "direction": self.direction, "length": self.length}


def blobs(rho: np.ndarray, threshold: float = 0.5, kernel: int = 3, min_area: int = 10) -> list[np.ndarray]:
    """Connected components of close(open(rho > threshold)), each at least ``min_area`` pixels."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel, kernel))
    m = (rho > threshold).astype(np.uint8)
    m = cv2.morphologyEx(cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((2, 2), np.uint8)), cv2.MORPH_CLOSE, k)
    n, lab = cv2.connectedComponents(m, connectivity=8)
    return [lab == i for i in range(1, n) if (lab == i).sum() >= min_area]


def first_nudge(
    rho: np.ndarray, length: float, first_point: str = "farthest", threshold: float = 0.5, kernel: int = 5
) -> Nudge | None:
    """N_1 and its direction from the uncertainty map (module docstring); None when rho has no blob."""
    if first_point not in ("farthest", "closest"):
        raise ValueError(f"first_point: expected 'farthest' or 'closest', got {first_point!r}")
    found = blobs(rho, threshold, kernel)
    if not found:
        return None
    best = max(found, key=lambda m: float(rho[m].mean()))
    ys, xs = np.nonzero(best)
    pts = np.column_stack([xs + 0.5, ys + 0.5]).astype(np.float32)
    hull = cv2.convexHull(pts).reshape(-1, 2).astype(np.float64)
    centre = pts.mean(axis=0).astype(np.float64)
    d = np.linalg.norm(hull - centre, axis=1)
    p = hull[int(np.argmax(d))] if first_point == "farthest" else _closest_on_polygon(hull, centre)
    direction = centre - p
    norm = np.linalg.norm(direction)
    if norm == 0:
        direction, norm = np.array([1.0, 0.0]), 1.0
    return Nudge((float(p[0]), float(p[1])), tuple(direction / norm), length, None, "first")


def _closest_on_polygon(poly: np.ndarray, c: np.ndarray) -> np.ndarray:
    best, best_d = poly[0], np.inf
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        ab = b - a
        t = 0.0 if not ab.any() else float(np.clip((c - a) @ ab / (ab @ ab), 0, 1))
        q = a + t * ab
        if np.linalg.norm(q - c) < best_d:
            best, best_d = q, np.linalg.norm(q - c)
    return best


def flow_kappa(vectors: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(kappa, v_min, v_max) of the covariance (eq. 3.5) of flow vectors (N, 2)."""
    v = np.asarray(vectors, dtype=np.float64)
    if len(v) < 2:
        return 0.0, np.array([1.0, 0.0]), np.array([0.0, 1.0])
    c = v - v.mean(axis=0)
    cov = c.T @ c / len(v)
    return covariance_kappa(cov)


def covariance_kappa(cov: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(kappa = |l_max| / |l_min|, v_min, v_max) of a symmetric 2x2 covariance; kappa = inf if l_min = 0 < l_max."""
    w, vec = np.linalg.eigh(np.asarray(cov, dtype=np.float64))
    lo, hi = abs(w[0]), abs(w[1])
    kappa = 0.0 if hi == 0 else (np.inf if lo == 0 else hi / lo)
    return float(kappa), vec[:, 0], vec[:, 1]


def choose_cluster(kappas: list[float], tau: float) -> int | None:
    """Index of the cluster to nudge: the second-largest kappa, or the largest when kappa_* <= tau."""
    if not kappas:
        return None
    order = np.argsort(-np.asarray(kappas, dtype=np.float64), kind="stable")
    if len(order) == 1:
        return int(order[0])
    second = int(order[1])
    return second if kappas[second] > tau else int(order[0])


def interior_point(mask: np.ndarray) -> tuple[float, float]:
    """The pixel centre deepest inside ``mask`` (distance-transform maximum): a point on the object itself."""
    dist = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    i, j = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return float(j + 0.5), float(i + 0.5)


def away_from(point, centre, axis=None) -> tuple[float, float]:
    """``axis`` (or the direction centre -> point when None) signed to point away from ``centre``; unit."""
    out = np.asarray(point, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
    if axis is not None:
        axis = np.asarray(axis, dtype=np.float64)
        out = axis if axis @ out >= 0 else -axis
    n = np.linalg.norm(out)
    return (1.0, 0.0) if n == 0 else (float(out[0] / n), float(out[1] / n))


def kappa_nudge(
    hypotheses: list[np.ndarray],
    flow: np.ndarray,
    centre,
    length: float,
    tau: float,
    min_pixels: int = 8,
    tau_move: float = 0.5,
    targets: list[np.ndarray] | None = None,
) -> Nudge | None:
    """The kappa policy over the hypotheses that moved in ``flow``; None when none did.

    ``hypotheses`` lie on the flow's pixels (where it starts); ``targets`` (default: the same masks)
    are the same hypotheses in the current frame, where the nudge point is taken.
    """
    mag = np.hypot(flow[..., 0], flow[..., 1])
    cands, kappas, axes = [], [], []
    for k, h in enumerate(hypotheses):
        sel = h & (mag > tau_move)
        if sel.sum() >= min_pixels:
            kappa, vmin, _ = flow_kappa(flow[sel])
            cands.append(k), kappas.append(kappa), axes.append(vmin)
    pick = choose_cluster(kappas, tau)
    if pick is None:
        return None
    k = cands[pick]
    p = interior_point((hypotheses if targets is None else targets)[k])
    return Nudge(p, away_from(p, centre, axes[pick]), length, k, f"kappa={kappas[pick]:.3g}")
