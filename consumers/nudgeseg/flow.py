"""Flow for the policy: ground truth with the injected errors of Table 3.3, or Ajna's prediction.

The thesis perturbs the flow's magnitude by +-eps_M percent and its angle by +-eps_A degrees; here each
pixel draws its own error uniformly in those ranges (seeded), so "eps_M = 10" means M' = M (1 + U(-0.1, 0.1)).
The uncertainty rho for the active step is Ajna's predicted standard deviation, or, for ground truth, the
occlusion mask (``info['occluded']``: pixels that land in view but hidden), which is where a flow network's
heteroscedastic uncertainty peaks (thesis 3.2.1: occlusion ~ 1 / conditioning).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def noisy_flow(flow: np.ndarray, eps_m: float, eps_a: float, rng: np.random.Generator) -> np.ndarray:
    """``flow`` (H, W, 2) with per-pixel magnitude error in +-eps_m percent and angle error in +-eps_a degrees."""
    if eps_m < 0 or eps_a < 0:
        raise ValueError(f"noise: eps_m and eps_a must be >= 0, got {eps_m}, {eps_a}")
    flow = np.asarray(flow, dtype=np.float64)
    if eps_m == 0 and eps_a == 0:
        return flow.copy()
    mag = np.hypot(flow[..., 0], flow[..., 1]) * (1 + rng.uniform(-eps_m, eps_m, flow.shape[:2]) / 100.0)
    ang = np.arctan2(flow[..., 1], flow[..., 0]) + np.radians(rng.uniform(-eps_a, eps_a, flow.shape[:2]))
    return np.stack([mag * np.cos(ang), mag * np.sin(ang)], axis=-1)


@dataclass
class FlowEstimate:
    flow: np.ndarray  # (H, W, 2) pixels, previous -> current frame
    rho: np.ndarray  # (H, W) uncertainty, larger = less certain (units depend on the source)
    valid: np.ndarray | None = None  # (H, W) bool: the pixel has a correspondence (None: everywhere)


class GroundTruthFlow:
    """The environment's exact flow with Table 3.3's injected errors (``eps_m`` percent, ``eps_a`` degrees)."""

    name = "gt"

    def __init__(self, eps_m: float = 0.0, eps_a: float = 0.0, seed: int = 0):
        noisy_flow(np.zeros((1, 1, 2)), eps_m, eps_a, np.random.default_rng(0))  # validates
        self.eps_m, self.eps_a = float(eps_m), float(eps_a)
        self.rng = np.random.default_rng(seed)

    def __call__(self, prev_obs: np.ndarray, obs: np.ndarray, info: dict) -> FlowEstimate:
        flow = noisy_flow(info["flow_all"], self.eps_m, self.eps_a, self.rng)
        flow[info["occluded"]] = 0.0  # hidden at the new frame: no correspondence to report
        return FlowEstimate(flow, info["occluded"].astype(np.float64), ~info["occluded"])


def ajna_available() -> bool:
    try:
        import ajna.predict  # noqa: F401
    except ImportError:
        return False
    return True


class AjnaFlow:
    """Ajna's flow and standard deviation (|std| over u, v) from the two observed images."""

    name = "ajna"

    def __init__(self, checkpoint: str | None = None):
        import torch  # noqa: F401  (only needed with Ajna)

        from ajna.predict import Predictor

        self.predictor = Predictor.from_checkpoint(checkpoint)

    def __call__(self, prev_obs: np.ndarray, obs: np.ndarray, info: dict) -> FlowEstimate:
        import torch

        def tensor(img):
            img = img if img.ndim == 3 else np.repeat(img[..., None], 3, -1)
            return torch.from_numpy(img.astype(np.float32) / 255.0).permute(2, 0, 1)

        x = torch.cat([tensor(prev_obs), tensor(obs)], 0)[None]
        flow, _, std = self.predictor(x)
        return FlowEstimate(
            flow[0].permute(1, 2, 0).numpy().astype(np.float64),
            np.linalg.norm(std[0].numpy(), axis=0).astype(np.float64),
        )


def flow_source(name: str, eps_m: float = 0.0, eps_a: float = 0.0, seed: int = 0, checkpoint: str | None = None):
    """``"gt"`` (noisy ground truth), ``"ajna"``, or ``"auto"`` (Ajna when installed, else ground truth)."""
    if name == "auto":
        name = "ajna" if ajna_available() else "gt"
    if name == "gt":
        return GroundTruthFlow(eps_m, eps_a, seed)
    if name == "ajna":
        if not ajna_available():
            raise ValueError("flow: 'ajna' asked for but the ajna package is not installed")
        return AjnaFlow(checkpoint)
    raise ValueError(f"flow: expected 'gt', 'ajna' or 'auto', got {name!r}")
