"""Scores against the ground-truth instances (eqs. 3.8-3.9).

Every ground-truth object visible in the frame (at least ``min_pixels`` pixels) is a trial. Predicted
masks are matched one-to-one to objects by the Hungarian assignment on IoU (a mask counts for one
object at most); an unmatched object scores IoU 0. Success at tau means IoU >= tau, so DR75 <= DR50
holds by construction. IoU_s is the mean IoU of the successes at 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


def object_ious(pred: np.ndarray, instance: np.ndarray, objects: list[int], min_pixels: int = 10) -> list[float]:
    """IoU of each visible object (ids in ``objects``) with its matched predicted segment (label image ``pred``)."""
    gts = [instance == o for o in objects if (instance == o).sum() >= min_pixels]
    segs = [pred == k for k in np.unique(pred) if k != 0]
    if not gts:
        return []
    if not segs:
        return [0.0] * len(gts)
    inter = np.array([[np.logical_and(g, s).sum() for s in segs] for g in gts], dtype=np.float64)
    area_g = np.array([g.sum() for g in gts], dtype=np.float64)[:, None]
    area_s = np.array([s.sum() for s in segs], dtype=np.float64)[None, :]
    m = inter / (area_g + area_s - inter)
    r, c = linear_sum_assignment(-m)
    out = np.zeros(len(gts))
    out[r] = m[r, c]
    return [float(x) for x in out]


@dataclass
class Scores:
    iou: float
    dr50: float  # percent
    dr75: float  # percent
    iou_s: float  # mean IoU of the DR50 successes (nan when there is none)
    objects: int
    nudges: float = float("nan")  # mean per episode

    def row(self) -> dict:
        return dict(
            IoU=self.iou, DR50=self.dr50, DR75=self.dr75, IoU_s=self.iou_s, objects=self.objects, nudges=self.nudges
        )


def summarise(ious: list[float], nudges: list[int] | None = None) -> Scores:
    a = np.asarray(ious, dtype=np.float64)
    if a.size == 0:
        raise ValueError("no objects to score")
    ok = a >= 0.5
    return Scores(
        float(a.mean()),
        float(100 * ok.mean()),
        float(100 * (a >= 0.75).mean()),
        float(a[ok].mean()) if ok.any() else float("nan"),
        int(a.size),
        float(np.mean(nudges)) if nudges else float("nan"),
    )
