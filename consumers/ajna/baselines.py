"""Classical optical flow on the same inputs: OpenCV's DIS (medium preset) and Farnebäck.

Neither predicts an uncertainty; their stand-in for Υ is the forward-backward inconsistency
|f_fw(x) + f_bw(x + f_fw(x))| in pixels (the classical occlusion test), so that the uncertainty metrics
and the application policies run unchanged on them.

:func:`ego_residual` is the other classical cue the applications need, GapFlyt's: the part of a flow that
the dominant image motion does not explain, |f(x) - (H x - x)| with H the homography fitted to the flow by
RANSAC. Where one plane (the gap's wall, a far backdrop) fills most of the view, H is the camera's motion
over it, and the residual is the parallax of what lies off that plane (the background seen through a hole)
or the motion of an independently moving object. It is the ``dis_residual`` row of ``ajna apply``.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import torch


def to_gray8(rgb: torch.Tensor) -> np.ndarray:
    """3 x H x W sRGB in [0, 1] -> H x W uint8 luma."""
    img = (rgb.clamp(0, 1).permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def dis_medium(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(a, b, None)


def farneback(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # OpenCV's documented example parameters: pyramid 0.5 x 3 levels, window 15, 3 iterations, poly_n 5, sigma 1.2
    return cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)


BASELINES: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "dis_medium": dis_medium,
    "farneback": farneback,
}


def fb_inconsistency(fw: np.ndarray, bw: np.ndarray) -> np.ndarray:
    """|f_fw(x) + f_bw(x + f_fw(x))| (H x W, pixels), f_bw sampled bilinearly (replicated at the border)."""
    h, w = fw.shape[:2]
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    back = cv2.remap(bw, u + fw[..., 0], v + fw[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.linalg.norm(fw + back, axis=-1)


def run_baseline(name: str, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Flow (2 x H x W) and forward-backward inconsistency (1 x H x W) of one 6 x H x W input."""
    a, b = to_gray8(x[:3]), to_gray8(x[3:])
    method = BASELINES[name]
    fw, bw = method(a, b), method(b, a)
    return torch.from_numpy(fw).permute(2, 0, 1), torch.from_numpy(fb_inconsistency(fw, bw))[None]


RESIDUAL_GRID = 4  # pixels between the flow samples the homography is fitted to
RESIDUAL_RANSAC_PX = 0.5  # inlier distance of the fit


def ego_residual(flow: np.ndarray) -> np.ndarray:
    """|flow - the flow of the RANSAC homography of flow| (H x W, pixels); flow H x W x 2. OpenCV's RANSAC draws
    from a fixed seed, so the result is deterministic; a flow with no homography (too few points) is its own
    residual."""
    h, w = flow.shape[:2]
    g = RESIDUAL_GRID
    v, u = np.mgrid[g // 2 : h : g, g // 2 : w : g]
    src = np.stack([u, v], -1).reshape(-1, 2).astype(np.float64) + 0.5
    dst = src + flow[v, u].reshape(-1, 2)
    H, _ = cv2.findHomography(src, dst, cv2.RANSAC, RESIDUAL_RANSAC_PX)
    if H is None:
        return np.linalg.norm(flow, axis=-1)
    uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    p = np.stack([uu, vv, np.ones_like(uu)], -1) @ H.T
    ego = p[..., :2] / p[..., 2:] - np.stack([uu, vv], -1)
    return np.linalg.norm(flow - ego, axis=-1)
