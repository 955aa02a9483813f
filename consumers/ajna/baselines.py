"""Classical optical flow on the same inputs: OpenCV's DIS (medium preset) and Farnebäck.

Neither predicts an uncertainty; their stand-in for Υ is the forward-backward inconsistency
|f_fw(x) + f_bw(x + f_fw(x))| in pixels (the classical occlusion test), so that the uncertainty metrics
and the application policies run unchanged on them.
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
