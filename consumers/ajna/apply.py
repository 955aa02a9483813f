"""The thesis's uncertainty-driven robot tasks (ch. 2.3.3-2.3.6) as library functions, scored on WorldGen task scenes.

Every policy reads one *score map* per frame pair (higher = more likely an obstacle / occlusion) and
never the images: Ajna's vector standard deviation (σ_u² + σ_v²)^½, or, to show what the uncertainty
buys, the same policy on the OpenCV baselines' forward-backward inconsistency, on the classical GapFlyt cue
(``dis_residual``: DIS flow less the dominant homography, :func:`ajna.baselines.ego_residual`) and on the
score a perfect sensor gives (:func:`ground_truth_score`; dodge: the independent motion |flow − flow of a static world|,
both reprojected from depth as in :mod:`ajna.data`, exactly zero on the static world and on a thrown
object before its launch; gap: depth; navigation: 1/depth on the forest's obstacles, nothing elsewhere;
pile: the occlusion mask). A score map is binarised at Otsu's threshold of its logarithm (no tuned
constant; gap: of the score itself, :func:`gap_mask`; dodge: the robust outliers of its logarithm,
:func:`outliers`, since an IMO is a small minority), then cleaned with morphology whose kernel scales with
the image (``W / 80``, odd, >= 3).

- dodge (2.3.3): :func:`imo_mask` (close, largest component) on each of three consecutive pairs,
  :func:`track` of the centroids -> predicted position and a safe direction away from it. DR (eq. 2.21)
  per *throw* (a trial is one throw, as in the thesis's 60 trials): :func:`dodge_trial`, from the
  per-scene keys ``throw_ids``, ``throw_launch_times`` and ``throw_closest_times`` and that throw's pixels
  of ``imo_mask``, compared by :func:`silhouette_iou`; the extra column is the mean IoU over its in-flight
  pairs.
- navigation (2.3.4): :func:`navigation_command` in the neighbourhood N (:func:`window_bounds`, centred on
  the pixel of the goal direction, :func:`goal_pixel` of the scene's ``goal``, with the spec's
  ``neighbourhood``): v_free = centre of the largest low-score region, Z_close, Z_o (second most unsafe of
  eight sectors, Z = 1/score), w (eq. 2.25), the blended direction (eq. 2.22) and a :class:`PID`
  (eq. 2.23-2.24). Scored: pixel distance of v_free to the dataset's ``safe_point`` (the same rule on
  ``free_mask``, docs/FORMAT.md).
- gap (2.3.5): :func:`gap_mask` from the score averaged over a scene's exploratory pairs (Otsu of the
  score, close, fill holes, open, largest component). The pairs are the manoeuvre's first image against
  each later one (frames 0-k), not consecutive frames: the thesis's manoeuvre captures "a number of images"
  and uses the flow "between these set of images"; the gap spec's diagonal moves the camera 2.1 cm a frame,
  which puts 0.34 px of parallax between the wall at 3 m and the background at 7.2 m at 160x120 per
  consecutive pair (occlusions under a pixel wide, invisible to any flow), and 2.4 px over the whole
  15 cm. :func:`safe_point` by the thesis's eq. 5.12 rule (docs/FORMAT.md); DR = share of scenes where
  :func:`gap_detected` (IoU >= 0.5 with one hole of frame 0's ``gap_mask``), and the safe-point error
  against frame 0's ``safe_point`` on the scenes whose detection is that point's hole B.
- pile (2.3.6, with the first step of NudgeSeg, 3.2.1): the camera moves both ways about view f (pairs
  f->f+1 and f->f-1, both scores in view f's pixels, combined by their maximum): the occlusions line the
  objects' silhouettes on the side each motion uncovers, so the two together outline every object that
  stands out of the table. :func:`pile_mask`: the high-score pixels, less the regions touching the image's
  edge (what leaves the view is no occlusion), grouped into blobs by a dilation (``W / 16``) and each blob
  filled by its convex hull (the thesis's hull of the blobs, per blob). IoU with the union of the object
  instance masks (:func:`pile_truth`: every instance but the background and the ground), on every frame
  with both neighbours. The ground-truth score is the occlusion of surface pixels in either direction
  (``~flow_fw_valid | ~flow_bw_valid``), so that row needs ``flow_bw``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch
from scipy import ndimage
from skimage.filters import threshold_otsu

from worldgen.data import DEFAULT_METADATA, OBJECT_METADATA, WorldGenDataset
from worldgen.format import FormatError, load_dataset_json

from .baselines import BASELINES, ego_residual, run_baseline
from .data import full_flow, linear_to_srgb, stack_frames, static_flow

THESIS_TABLE_2_2 = {
    "dodge": ("DR %", 89.2),
    "gap": ("DR %", 91.0),
    "navigate": ("safe pt. err px", 4.1),
    "pile": ("IoU", None),
}
MIN_IMO_PIXELS = 20
RESIDUAL_OF = "dis_medium"  # the flow whose ego_residual is the dis_residual row


def kernel(width: int) -> np.ndarray:
    k = max(3, int(round(width / 80)) | 1)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def binarize(score: np.ndarray, log: bool = True) -> np.ndarray:
    """score > Otsu's threshold of log(score), or of the score itself with ``log=False`` (all False for a
    constant map)."""
    s = score.astype(np.float64)
    s = np.log(np.maximum(s, 1e-6)) if log else s
    if np.ptp(s) < 1e-9:
        return np.zeros(score.shape, bool)
    return s > threshold_otsu(s)


def outliers(score: np.ndarray, k: float = 3.0) -> np.ndarray:
    """log(score) > median + k·σ̂, σ̂ = 1.4826·MAD (the normal-consistent robust spread), k = 3: the pixels
    that stand out from the map's bulk. Otsu assumes two classes of comparable size; an independently moving
    object is a small minority of the image (often < 0.5 %), and Otsu then splits the background's spread."""
    s = np.log(np.maximum(score.astype(np.float64), 1e-6))
    med = np.median(s)
    return s > med + k * 1.4826 * np.median(np.abs(s - med))


def largest_component(mask: np.ndarray) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(mask, bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def _open(m, k):
    return cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool)


def _close(m, k):
    return cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else float("nan")


def filled(mask: np.ndarray) -> np.ndarray:
    """The mask's convex hull, filled (all False for an empty mask)."""
    out = np.zeros(mask.shape, np.uint8)
    pts = np.argwhere(mask)[:, ::-1].astype(np.int32)
    if len(pts):
        cv2.fillConvexPoly(out, cv2.convexHull(pts), 1)
    return out.astype(bool) | mask


def silhouette_iou(detection: np.ndarray, truth: np.ndarray) -> float:
    """IoU of the filled silhouettes (:func:`filled`) of a detection and a thrown object's pixels: eq. 2.21's
    IoU for dodging. A throw's pixels are thin (the quadrotor's arms and legs, the airplane's wings): over the
    recipe's in-flight pairs their own convex hull has a median IoU of 0.40 with them, under 0.5 in 85 % of
    pairs at 320x240, so a blob-shaped detection -- all any score map thresholded and closed gives -- could
    not reach 0.5 even where it covers the object exactly."""
    return iou(filled(detection), filled(truth))


# ---- dodging (2.3.3) ----


def imo_mask(score: np.ndarray) -> np.ndarray:
    """Independently moving object: the largest component of the :func:`outliers` after a closing. No opening: a thrown
    object is often under 30 pixels across its flight, and an opening by the image-scaled kernel erases
    half of it; isolated specks lose to the object in the largest-component step anyway."""
    return largest_component(_close(outliers(score), kernel(score.shape[1])))


@dataclass
class Track:
    centroids: list[tuple[float, float]]  # (u, v) of the detection in each of the three pairs
    predicted: tuple[float, float]  # extrapolated one pair ahead
    safe_direction: tuple[float, float]  # unit image-plane direction to move in


def track(masks: list[np.ndarray]) -> Track | None:
    """Track a detection over three pairs by its centroid; None if any of them is empty."""
    if len(masks) != 3 or any(not m.any() for m in masks):
        return None
    cs = [tuple(float(x) + 0.5 for x in np.argwhere(m)[:, ::-1].mean(0)) for m in masks]
    vel = ((cs[2][0] - cs[0][0]) / 2, (cs[2][1] - cs[0][1]) / 2)
    pred = (cs[2][0] + vel[0], cs[2][1] + vel[1])
    h, w = masks[0].shape
    away = (w / 2 - pred[0], h / 2 - pred[1])  # from the obstacle's predicted image position to the centre
    n = math.hypot(*away)
    if n < 1e-6:  # head-on: sideways to the motion
        away, n = (-vel[1], vel[0]), math.hypot(vel[0], vel[1])
    safe = (away[0] / n, away[1] / n) if n > 1e-6 else (1.0, 0.0)
    return Track(cs, pred, safe)


# ---- navigation (2.3.4) ----


@dataclass
class NavigationCommand:
    v_free: tuple[float, float] | None  # centre of the largest free region in N (the method's safe point), pixels
    z_close: float
    z_o: float
    w: float
    direction: tuple[float, float]  # eq. 2.22: (1 - w) v_g + w v_free, pixels


def window_bounds(
    shape: tuple[int, int], centre: tuple[float, float], neighbourhood: float
) -> tuple[int, int, int, int]:
    """N as docs/FORMAT.md defines it for the forest safe point: rows i0:i1, columns j0:j1 of the pixels within
    ``neighbourhood * W`` of ``centre`` (floor / ceil of the box edges, clipped to the image)."""
    h, w = shape
    half = neighbourhood * w
    u, v = centre
    j0, j1 = int(np.clip(np.floor(u - half), 0, w)), int(np.clip(np.ceil(u + half), 0, w))
    i0, i1 = int(np.clip(np.floor(v - half), 0, h)), int(np.clip(np.ceil(v + half), 0, h))
    return i0, i1, j0, j1


def navigation_command(
    score: np.ndarray, goal: tuple[float, float], neighbourhood: float = 0.25, delta: float = 0.1
) -> NavigationCommand:
    """Eq. 2.22 and 2.25 with Z = 1 / score (higher score = closer) over N (:func:`window_bounds` around the
    goal direction's pixel ``goal``)."""
    i0, i1, j0, j1 = window_bounds(score.shape, goal, neighbourhood)
    if i1 <= i0 or j1 <= j0:
        h, w = score.shape
        raise ValueError(f"navigation: the goal pixel {goal} puts N outside the {w}x{h} image")
    window = score[i0:i1, j0:j1]
    free = largest_component(~binarize(score)[i0:i1, j0:j1])
    v_free = None
    if free.any():
        c = np.argwhere(free).mean(0)
        v_free = (float(c[1]) + j0 + 0.5, float(c[0]) + i0 + 0.5)
    z = 1.0 / np.maximum(window.astype(np.float64), 1e-6)
    z_close = float(z.min())
    ii, jj = np.mgrid[i0:i1, j0:j1]
    sector = ((np.arctan2(ii + 0.5 - goal[1], jj + 0.5 - goal[0]) + math.pi) / (2 * math.pi) * 8).astype(int) % 8
    z_sectors = [float(z[sector == s].min()) for s in range(8) if (sector == s).any()]
    farther = [x for x in z_sectors if x > z_close + delta * z_close]
    z_o = min(farther) if farther else z_close
    wt = 1.0 / (1.0 + math.exp(-z_o / z_close))
    target = v_free if v_free is not None else goal
    direction = ((1 - wt) * goal[0] + wt * target[0], (1 - wt) * goal[1] + wt * target[1])
    return NavigationCommand(v_free, z_close, z_o, wt, direction)


@dataclass
class PID:
    """Eq. 2.24 on the heading error e(t) = ṽ_g(t) - ṽ_curr(t) (eq. 2.23), any vector size."""

    kp: float
    ki: float
    kd: float
    integral: np.ndarray | None = None
    previous: np.ndarray | None = field(default=None)

    def step(self, error, dt: float) -> np.ndarray:
        e = np.asarray(error, dtype=np.float64)
        self.integral = e * dt if self.integral is None else self.integral + e * dt
        derivative = np.zeros_like(e) if self.previous is None else (e - self.previous) / dt
        self.previous = e
        return self.kp * e + self.ki * self.integral + self.kd * derivative


# ---- gap (2.3.5) ----


def gap_mask(scores: list[np.ndarray]) -> np.ndarray:
    """The gap from the mean score over the exploratory pairs: Otsu's threshold of the score itself (not of its
    logarithm), close, fill holes, open, largest component. A hole's score is a plateau set by its parallax,
    the wall's spreads over orders of magnitude near zero; in log space that spread is the larger mode and
    Otsu splits the wall instead of cutting out the hole (classical residual: 1 of 6 scenes against 4)."""
    k = kernel(scores[0].shape[1])
    m = _close(binarize(np.mean(scores, axis=0), log=False), k)
    return largest_component(_open(ndimage.binary_fill_holes(m), k))


def safe_point(gap: np.ndarray, foreground: np.ndarray | None = None) -> tuple[float, float] | None:
    """Eq. 5.12 as docs/FORMAT.md states it: F = the ``foreground`` (wall) pixels in B's box grown by
    (size // 2 + 1) on every side (default: every pixel outside B); x_s = median(F) if |F| >= |B| else
    median(B), per coordinate."""
    if not gap.any():
        return None
    ii, jj = np.nonzero(gap)
    hi, hj = (ii.max() - ii.min() + 1) // 2 + 1, (jj.max() - jj.min() + 1) // 2 + 1
    band = np.zeros_like(gap)
    band[max(ii.min() - hi, 0) : ii.max() + hi + 1, max(jj.min() - hj, 0) : jj.max() + hj + 1] = True
    f = band & (~gap if foreground is None else foreground)
    pts = np.argwhere(f) if f.sum() >= gap.sum() else np.argwhere(gap)
    med = np.median(pts, 0)
    return float(med[1]) + 0.5, float(med[0]) + 0.5


# ---- pile (2.3.6) ----


def pile_mask(score: np.ndarray) -> np.ndarray:
    """Foreground (the pile) from the score of camera motions about one view (module docstring): the
    :func:`binarize` pixels off the image's edge, grouped by a dilation of ``W / 16`` into blobs, each blob
    replaced by the convex hull of its pixels. A thin occlusion sliver on each side of an object is enough."""
    h, w = score.shape
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binarize(score).astype(np.uint8), connectivity=8)
    x, y, bw, bh = (stats[:, i] for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    inner = (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h)
    inner[0] = False  # label 0: the low-score pixels
    cue = inner[labels]
    g = max(3, int(round(w / 16)) | 1)
    groups = cv2.dilate(cue.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (g, g)))
    n, blobs = cv2.connectedComponents(groups, connectivity=8)
    out = np.zeros((h, w), np.uint8)
    for k in range(1, n):
        pts = np.argwhere((blobs == k) & cue)[:, ::-1].astype(np.int32)  # (x, y)
        cv2.fillConvexPoly(out, cv2.convexHull(pts), 1)
    return out.astype(bool)


def pile_views(before: dict, sample: dict) -> torch.Tensor:
    """The two motions about view f as a batch of network inputs (2 x 6 x H x W): (f, f+1) and (f, f-1), from
    the pairs (f-1, f) = ``before`` and (f, f+1) = ``sample``."""
    f0 = linear_to_srgb(sample["frame0"]["rgb"])
    return torch.stack(
        [
            stack_frames(f0, linear_to_srgb(sample["frame1"]["rgb"])),
            stack_frames(f0, linear_to_srgb(before["frame0"]["rgb"])),
        ]
    )


# ---- scoring on WorldGen datasets ----

GROUND_CLASS = 1  # the pile generator's class table: 0 background, 1 ground (worldgen/generators/pile.py)


def pile_truth(frame: dict) -> np.ndarray:
    """The union of the objects' instance masks: every instance but the background (0) and the ground."""
    ids = frame["object_ids"].numpy().astype(np.int64)
    ground = ids[frame["object_classes"].numpy().astype(np.int64) == GROUND_CLASS]
    inst = frame["instance"][0].numpy()
    return (inst > 0) & ~np.isin(inst, ground)


def gap_detected(detection: np.ndarray, gap: np.ndarray) -> bool:
    """Eq. 2.21's success for the gap: IoU >= 0.5 with one 8-connected region of ``gap_mask`` (one visible
    hole; every hole clears the robot, and ``gap_mask`` images them all while a policy picks one)."""
    n, labels = cv2.connectedComponents(gap.astype(np.uint8), connectivity=8)
    return any(iou(detection, labels == k) >= 0.5 for k in range(1, n))


def dodge_trial(flying: list[bool], ious: list[float]) -> bool | None:
    """Eq. 2.21 for one throw, pairs in time order: ``flying[t]`` = the throw is launched, before its closest
    approach and visible in pair t; ``ious[t]`` = the policy's detection against its pixels. None when the
    throw is never in flight in three consecutive pairs (no trial); else success = IoU >= 0.5 in all three
    pairs of some such window (the three detections the tracker needs to predict where it hits)."""
    windows = [t for t in range(2, len(flying)) if all(flying[t - 2 : t + 1])]
    if not windows:
        return None
    return any(all(ious[j] >= 0.5 for j in (t - 2, t - 1, t)) for t in windows)


def goal_pixel(frame: dict) -> tuple[float, float] | None:
    """Where the direction to the scene's ``goal`` meets the image (pinhole), None when it is behind the camera."""
    g = frame["world_to_camera"].numpy() @ np.append(frame["goal"].numpy(), 1.0)
    if g[2] <= 1e-9:
        return None
    p = frame["K"].numpy() @ g[:3]
    return float(p[0] / p[2]), float(p[1] / p[2])


def forest_neighbourhood(root) -> float:
    """The forest spec's ``neighbourhood`` (fraction of the width) the dataset's safe points were made with."""
    gen = load_dataset_json(root)["spec"]["generator"]
    return float((gen.get("forest") or {}).get("neighbourhood", 0.25))


TASK_MODALITIES = {
    "dodge": ["imo_mask"],
    "gap": ["gap_mask", "safe_point"],
    "navigate": ["safe_point"],
    "pile": ["flow_bw_valid"],
}
TASK_KEYS = {
    "dodge": ("throw_ids", "throw_launch_times", "throw_closest_times"),
    "gap": (),
    "navigate": ("goal", "obstacle_ids"),
    "pile": (),
}
BASE_MODALITIES = ["rgb", "flow_fw", "flow_fw_valid", "depth", "instance"]


def ground_truth_score(task: str, sample: dict) -> np.ndarray:
    """The score a perfect sensor would hand the policy (module docstring)."""
    f0 = sample["frame0"]
    inst = f0["instance"][0].numpy()
    if task == "dodge":
        flow, surface = full_flow(sample)
        return np.where(surface.numpy(), (flow - static_flow(sample)).norm(dim=0).numpy(), 0.0) + 1e-3
    depth = f0["depth"][0].numpy().astype(np.float64)
    finite = np.isfinite(depth)
    if task == "gap":
        return np.where(finite, depth, np.max(depth[finite], initial=1.0) * 2 + 1)
    if task == "navigate":
        obstacle = np.isin(inst, f0["obstacle_ids"].numpy().astype(np.int64)) & finite & (depth > 0)
        return np.where(obstacle, 1.0 / np.where(obstacle, depth, 1.0), 1e-3)
    occluded = ~(f0["flow_fw_valid"][0] & f0["flow_bw_valid"][0]).numpy()  # pile: either motion
    return (occluded & finite).astype(np.float64) + 1e-3


def _scores(sample: dict, predictor, baselines: bool, task: str, before: dict | None = None) -> dict[str, np.ndarray]:
    """Every method's score map of one pair; for the pile, of view f's two motions (``before`` = pair f-1),
    combined by their maximum."""
    if task == "pile":
        x = pile_views(before, sample)
    else:
        x = stack_frames(linear_to_srgb(sample["frame0"]["rgb"]), linear_to_srgb(sample["frame1"]["rgb"]))[None]
    _, _, std = predictor(x)
    out = {"ajna": std.norm(dim=1).amax(dim=0).numpy()}
    if baselines:
        for name in BASELINES:
            runs = [run_baseline(name, xi) for xi in x]
            out[name] = np.max([fb[0].numpy() for _, fb in runs], axis=0)
            if name == RESIDUAL_OF:
                out[RESIDUAL_OF.split("_")[0] + "_residual"] = np.max(
                    [ego_residual(flow.permute(1, 2, 0).numpy()) + 1e-3 for flow, _ in runs], axis=0
                )
        out["ground_truth"] = ground_truth_score(task, sample)
    return out


def _dodge_trials(samples: list[dict], scores: list[dict], methods: list[str], per: dict, extra: dict) -> None:
    """:func:`dodge_trial` for every throw of one scene; ``extra`` collects the IoU of every in-flight pair."""
    f = samples[0]["frame0"]
    for tid, t0, tc in zip(
        f["throw_ids"].numpy().astype(np.int64), f["throw_launch_times"].numpy(), f["throw_closest_times"].numpy()
    ):
        flying, ious = [], {m: [] for m in methods}
        for s, sm in zip(samples, scores):
            fr = s["frame0"]
            truth = fr["imo_mask"][0].numpy() & (fr["instance"][0].numpy() == tid)
            t = float(fr["timestamp"])
            flying.append(bool(t0 - 1e-9 <= t <= tc + 1e-9 and truth.sum() >= MIN_IMO_PIXELS))
            for m in methods:
                ious[m].append(silhouette_iou(imo_mask(sm[m]), truth) if flying[-1] else float("nan"))
        for m in methods:
            ok = dodge_trial(flying, ious[m])
            if ok is not None:
                per.setdefault(m, []).append(100.0 * ok)
                extra.setdefault(m, []).extend(v for v, fl in zip(ious[m], flying) if fl)


def run_task(task: str, root, predictor, baselines: bool = True, max_scenes: int | None = None) -> dict:
    """Score ``task`` on every scene of ``root``; returns {method: {metric: value}} plus the counts."""
    try:
        ds = WorldGenDataset(
            root,
            BASE_MODALITIES + TASK_MODALITIES[task],
            pairs=True,
            metadata=DEFAULT_METADATA + OBJECT_METADATA + TASK_KEYS[task],
        )
        if len(ds):
            ds[0]
    except (ValueError, FormatError) as e:
        raise ValueError(
            f"{e} (ajna apply {task} needs a {task if task != 'navigate' else 'forest'} "
            f"task dataset with flow_fw{', flow_bw' if task == 'pile' else ''}, depth and instance)"
        ) from None
    by_scene: dict[int, list[int]] = {}
    for k, (a, _) in enumerate(ds.items):
        by_scene.setdefault(a.scene, []).append(k)
    scenes = sorted(by_scene)[:max_scenes] if max_scenes else sorted(by_scene)
    neighbourhood = forest_neighbourhood(root) if task == "navigate" else None
    per: dict[str, list[float]] = {}
    extra: dict[str, list[float]] = {}
    for sc in scenes:
        samples = [ds[k] for k in sorted(by_scene[sc], key=lambda k: ds.items[k][0].frame)]
        if task == "pile":  # views with both neighbours: (before, sample) = pairs (f-1, f), (f, f+1)
            views = [
                (a, b)
                for a, b in zip(samples, samples[1:])
                if int(a["frame0"]["frame"]) + 1 == int(b["frame0"]["frame"])
            ]
            samples = [b for _, b in views]
            scores = [_scores(b, predictor, baselines, task, before=a) for a, b in views]
            if not scores:
                continue
        elif task == "gap":  # the manoeuvre's images against its first: (frame 0, frame k), k = 1 .. n-1
            scores = [
                _scores({"frame0": samples[0]["frame0"], "frame1": s["frame1"]}, predictor, baselines, task)
                for s in samples
            ]
        else:
            scores = [_scores(s, predictor, baselines, task) for s in samples]
        methods = list(scores[0])
        if task == "dodge":
            _dodge_trials(samples, scores, methods, per, extra)
        elif task == "gap":
            truth = samples[0]["frame0"]  # the scores are in the first frame's pixels
            b = largest_component(truth["gap_mask"][0].numpy())
            for m in methods:
                mean = np.mean([s[m] for s in scores], axis=0)
                g = gap_mask([mean])
                per.setdefault(m, []).append(100.0 * gap_detected(g, truth["gap_mask"][0].numpy()))
                sp, ref = safe_point(g, ~binarize(mean, log=False)), truth["safe_point"].numpy()
                if sp is not None and np.all(np.isfinite(ref)) and iou(g, b) >= 0.5:
                    extra.setdefault(m, []).append(math.hypot(sp[0] - ref[0], sp[1] - ref[1]))
        elif task == "navigate":
            for s, sm in zip(samples, scores):
                ref, goal = s["frame0"]["safe_point"].numpy(), goal_pixel(s["frame0"])
                if goal is None or not np.all(np.isfinite(ref)):
                    continue
                for m in methods:
                    cmd = navigation_command(sm[m], goal, neighbourhood)
                    if cmd.v_free is not None:
                        per.setdefault(m, []).append(math.hypot(cmd.v_free[0] - ref[0], cmd.v_free[1] - ref[1]))
                    extra.setdefault(m, []).append(100.0 * (cmd.v_free is not None))
        else:  # pile
            for s, sm in zip(samples, scores):
                truth = pile_truth(s["frame0"])
                for m in methods:
                    per.setdefault(m, []).append(iou(pile_mask(sm[m]), truth))
    label, extra_label = {
        "dodge": ("DR %", "mean IoU"),
        "gap": ("DR %", "safe pt. err px"),
        "navigate": ("safe pt. err px", "found %"),
        "pile": ("IoU", None),
    }[task]
    table = {
        "task": task,
        "data": str(root),
        "scenes": len(scenes),
        "metric": label,
        "extra_metric": extra_label,
        "thesis": THESIS_TABLE_2_2[task][1],
        "methods": {},
    }
    for m, values in per.items():
        row = {"value": float(np.nanmean(values)) if values else float("nan"), "trials": len(values)}
        if extra_label:
            ex = extra.get(m, [])
            row["extra"] = float(np.nanmean(ex)) if ex else float("nan")
        table["methods"][m] = row
    return table


def format_apply_table(task: str, table: dict) -> str:
    thesis = table["thesis"]
    lines = [
        f"{table['data']}: {task}, {table['scenes']} scenes; thesis Table 2.2 (Ajna): "
        f"{table['metric']} = {thesis if thesis is not None else 'qualitative only'}",
        f"{'method':<14}{table['metric']:>18}{'trials':>8}"
        + (f"{table['extra_metric']:>18}" if table["extra_metric"] else ""),
    ]
    for m, row in table["methods"].items():
        cell = f"{row['extra']:>18.2f}" if table["extra_metric"] else ""
        lines.append(f"{m:<14}{row['value']:>18.2f}{row['trials']:>8}{cell}")
    return "\n".join(lines)
