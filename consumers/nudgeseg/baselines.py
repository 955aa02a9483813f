"""Baselines on the same seeded episodes, for the active/passive contrast of Table 3.2.

- ``one_nudge`` (0-MMS-like): the same active step and first nudge point as NudgeSeg, but a single
  nudge ``factor`` times as long, and the clusters of that one flow field are the answer (0-MMS
  segments the motion of one large nudge; here from the flow, not from events).
- ``passive``: single-frame graph-based segmentation (Felzenszwalb-Huttenlocher, scikit-image) of
  the observed image, with no motion at all. As in the thesis (3.3.2.3) it is run on every frame of
  the NudgeSeg episode and the best-scoring frame is kept.
"""

from __future__ import annotations

import numpy as np
from skimage.segmentation import felzenszwalb

from .cluster import cluster_flow
from .episode import Episode, Params, Step, active_step
from .policy import Nudge
from .refine import labels, propagate


def one_nudge(env, flow_source, seed: int, p: Params = Params(), factor: float = 3.0) -> Episode:
    ep = Episode()
    obs, info, _, _, nudge = active_step(env, flow_source, seed, p, ep)
    big = Nudge(nudge.point, nudge.direction, nudge.length * factor, None, "one large nudge")
    prev = obs
    obs, _, _, _, info = env.step(big.action())
    est = flow_source(prev, obs, info)
    hyps = [
        h
        for h in (propagate(c, est.flow, valid=est.valid) for c in cluster_flow(est.flow, p.cluster))
        if h.sum() >= p.cluster.min_area
    ]
    ep.steps.append(Step(big.action(), big.reason, obs, labels(hyps, obs.shape[:2]), est.flow, info["instance"]))
    ep.hypotheses, ep.info, ep.nudges = hyps, info, 1
    return ep


def passive(image: np.ndarray, scale: float = 60.0, sigma: float = 0.6, min_size: int = 15) -> np.ndarray:
    """Label image (1..K) of a single RGB or monochrome frame."""
    img = image if image.ndim == 3 else np.repeat(image[..., None], 3, -1)
    return felzenszwalb(img, scale=scale, sigma=sigma, min_size=min_size).astype(np.int32) + 1
