"""One NudgeSeg episode in a :class:`worldgen.interactive.PileEnv` (thesis 3.2, Fig. 3.4).

1. Active step: the camera moves sideways by ``baseline`` metres; the flow between the two views
   gives rho (first nudge, eq. 3.1) and, by its parallax against the table plane (a RANSAC
   homography of the flow; residual > ``parallax`` px), the pile's foreground. The foreground is
   not in the thesis: it is what lets the loop know which part of the pile no hypothesis explains yet.
2. Interactive steps: after each nudge the flow is clustered (DBSCAN, eqs. 3.2-3.4), the previous
   hypotheses are warped by it and refined with the new clusters (Algorithm 1). The next nudge goes,
   in this order, to the largest part of the (warped) foreground that no hypothesis covers, else by
   the kappa policy (eq. 3.5), while the hypothesis still changes.
3. Verification and termination (3.2.3): once the mean IoU between H_i and H_{i-n} exceeds
   ``tau_stop``, every hypothesis is nudged once on its own; if one splits into several clusters the
   interactive steps resume, otherwise the episode ends. ``max_nudges`` bounds the whole episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from .cluster import ClusterParams, cluster_flow
from .policy import Nudge, away_from, first_nudge, interior_point, kappa_nudge
from .refine import labels, mean_iou, propagate, refine


@dataclass(frozen=True)
class Params:
    baseline: float = 0.08  # metres the camera moves for the active step
    length: float = 10.0  # pixels a nudge sweeps (at 160 x 120)
    verify_length: float = 6.0
    first_point: str = "farthest"  # eq. 3.1 (see policy)
    tau_kappa: float = 2.0
    tau_h: float = 0.5  # Algorithm 1
    tau_stop: float = 0.9  # mean IoU between H_i and H_{i-n} for "stable"
    stable_n: int = 2
    parallax: float = 0.7  # pixels off the table's homography -> foreground
    max_nudges: int = 20
    cluster: ClusterParams = ClusterParams()


@dataclass
class Step:
    action: dict
    reason: str
    obs: np.ndarray
    hypothesis: np.ndarray  # label image after this step
    flow: np.ndarray  # the policy's flow into this frame
    instance: np.ndarray | None = None  # ground truth of this frame (scoring, recording)


@dataclass
class Episode:
    steps: list[Step] = field(default_factory=list)
    hypotheses: list[np.ndarray] = field(default_factory=list)  # final masks
    nudges: int = 0
    info: dict | None = None  # last env info (ground truth)
    verified: bool = False


def table_parallax(flow: np.ndarray, threshold: float) -> np.ndarray:
    """Pixels whose flow departs from the dominant plane's homography by more than ``threshold`` px."""
    h, w = flow.shape[:2]
    ys, xs = np.mgrid[0:h:2, 0:w:2]
    src = np.column_stack([xs.ravel() + 0.5, ys.ravel() + 0.5]).astype(np.float32)
    dst = src + flow[ys.ravel(), xs.ravel()].astype(np.float32)
    H, _ = cv2.findHomography(src, dst, cv2.RANSAC, 0.3)
    if H is None:
        return np.zeros((h, w), dtype=bool)
    gy, gx = np.mgrid[0:h, 0:w]
    pts = np.stack([gx + 0.5, gy + 0.5, np.ones_like(gx, dtype=np.float64)], -1) @ H.T
    pred = pts[..., :2] / pts[..., 2:3]
    res = np.linalg.norm(np.stack([gx + 0.5, gy + 0.5], -1) + flow - pred, axis=-1)
    m = (res > threshold).astype(np.uint8)
    m = cv2.morphologyEx(m, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return m.astype(bool)


def warp_values(values: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Forward-splat a scalar map by the flow (the largest value wins a target pixel)."""
    h, w = values.shape
    ys, xs = np.mgrid[0:h, 0:w]
    tx = np.floor(xs + 0.5 + flow[..., 0]).astype(np.int64).ravel()
    ty = np.floor(ys + 0.5 + flow[..., 1]).astype(np.int64).ravel()
    ok = (tx >= 0) & (tx < w) & (ty >= 0) & (ty < h)
    out = np.zeros_like(values, dtype=np.float64)
    np.maximum.at(out, (ty[ok], tx[ok]), values.ravel()[ok])
    return out


def _centre(mask: np.ndarray, fallback) -> tuple[float, float]:
    ys, xs = np.nonzero(mask)
    return (float(xs.mean() + 0.5), float(ys.mean() + 0.5)) if len(xs) else fallback


def active_step(env, flow_source, seed: int, p: Params, ep: Episode):
    """Reset, move the camera, and return (obs, info, pile foreground, first nudge) in the moved view."""
    obs, info = env.reset(seed=seed)
    shape = obs.shape[:2]
    ep.steps.append(
        Step(
            {"kind": "reset", "seed": seed},
            "reset",
            obs,
            np.zeros(shape, np.int32),
            np.zeros((*shape, 2)),
            info["instance"],
        )
    )
    prev = obs
    obs, _, _, _, info = env.step({"kind": "move", "move": (p.baseline, 0.0, 0.0)})
    est = flow_source(prev, obs, info)
    # rho and the parallax live on the first view's pixels: warp both into the current view
    pile = propagate(table_parallax(est.flow, p.parallax), est.flow, valid=est.valid)
    rho = warp_values(est.rho, est.flow)
    ep.steps.append(
        Step(
            {"kind": "move", "move": (p.baseline, 0.0, 0.0)},
            "active",
            obs,
            np.zeros(shape, np.int32),
            est.flow,
            info["instance"],
        )
    )
    centre = _centre(pile, (shape[1] / 2, shape[0] / 2))
    nudge = first_nudge(rho, p.length, p.first_point)
    if nudge is None:  # no uncertainty blob: push the pile's foreground from its far side
        pt = interior_point(pile) if pile.any() else centre
        nudge = Nudge(pt, away_from(pt, centre), p.length, None, "first (no rho blob)")
    return obs, info, pile, centre, nudge


def run_episode(env, flow_source, seed: int, p: Params = Params(), record: bool = True) -> Episode:
    """Segment the pile of ``env.reset(seed=seed)``; the returned episode holds every step."""
    ep = Episode()
    obs, info, pile, centre, nudge = active_step(env, flow_source, seed, p, ep)
    shape = obs.shape[:2]
    hyps: list[np.ndarray] = []
    tried = np.zeros(shape, bool)  # foreground where a nudge found nothing to move
    pile_part = tried
    history: list[list[np.ndarray]] = []
    verify: list[int] | None = None  # indices still to verify, None when not verifying
    while nudge is not None and ep.nudges < p.max_nudges:
        prev = obs
        obs, _, _, _, info = env.step(nudge.action())
        ep.nudges += 1
        est = flow_source(prev, obs, info)
        # the flow starts on the previous frame's pixels: refine there (refine's docstring), then warp
        clusters = cluster_flow(est.flow, p.cluster)
        before = len(hyps)
        refined = refine(hyps, clusters, p.tau_h, p.cluster.min_area, est.flow, est.valid)
        split = len(refined) > before
        kept = [
            (h, w)
            for h, w in ((h, propagate(h, est.flow, valid=est.valid)) for h in refined)
            if w.sum() >= p.cluster.min_area
        ]
        at_flow = [h for h, _ in kept]  # on the flow's pixels (frame i), for the kappa policy
        hyps = [w for _, w in kept]
        # the clusters are on frame i's pixels like the pile: join them there, then warp both to frame j
        pile = propagate(pile | np.any(clusters, axis=0) if clusters else pile, est.flow, valid=est.valid)
        if record:
            ep.steps.append(Step(nudge.action(), nudge.reason, obs, labels(hyps, shape), est.flow, info["instance"]))
        # stability compares the refinement, not the motion: earlier hypotheses are warped along
        history = [[propagate(h, est.flow, valid=est.valid) for h in hs] for hs in history[-p.stable_n :]]
        history.append(hyps)
        centre = _centre(pile, centre)
        if verify is not None:  # a verification nudge: did its target split?
            target = nudge.target
            if len(clusters) >= 2 and target is not None and split:
                verify = None  # it split: back to the interactive steps
            elif not [k for k in verify if k < len(hyps)]:
                ep.verified = True
                break
        last, nudge = nudge, None
        if verify is None:
            covered = np.any(hyps, axis=0) if hyps else np.zeros(shape, bool)
            if last.reason == "unexplained" and not any((c & pile_part).any() for c in clusters):
                # the part itself did not move (empty table, or the sweep pushed something else): stop asking
                tried |= cv2.dilate(pile_part.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
            left = pile & ~tried & ~cv2.dilate(covered.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            # a rim one or two pixels wide along a hypothesis is the masks' error, not an unexplained object
            left = cv2.morphologyEx(left.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
            n, lab = cv2.connectedComponents(left)
            parts = [lab == i for i in range(1, n) if (lab == i).sum() >= p.cluster.min_area]
            stable = len(history) > p.stable_n and mean_iou(hyps, history[-1 - p.stable_n]) >= p.tau_stop
            if parts:
                pile_part = max(parts, key=lambda m: int(m.sum()))
                pt = interior_point(pile_part)
                nudge = Nudge(pt, away_from(pt, centre), p.length, None, "unexplained")
            elif not stable:
                nudge = kappa_nudge(
                    at_flow, est.flow, centre, p.length, p.tau_kappa, tau_move=p.cluster.tau_move, targets=hyps
                )
            if nudge is None:
                verify = list(range(len(hyps)))
        verify = None if verify is None else [k for k in verify if k < len(hyps)]  # merges shrink the list
        if verify:
            k = verify.pop(0)
            pt = interior_point(hyps[k])
            nudge = Nudge(pt, away_from(pt, centre), p.verify_length, k, "verify")
    ep.hypotheses = hyps
    ep.info = info
    return ep
