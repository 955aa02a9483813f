"""Photometric lens and sensor effects on linear rgb, in the order light meets them.

1. glare/bloom (optics): the part of each pixel above ``bloom_threshold`` is blurred with a Gaussian of
   sigma = ``bloom_sigma`` x image diagonal (cv2.GaussianBlur) and added back, scaled by ``bloom``;
2. exposure: x 2^exposure (stops);
3. sensor: with ``full_well`` electrons at rgb = 1, electrons ~ Poisson(x · full_well) (shot noise) plus
   N(0, read_noise²) (read noise), back to rgb units;
4. saturation: clipped to [0, 1];
5. response: ``gamma`` != 1 gives rgb = x^(1/gamma) (then rgb is no longer linear; dataset.json's camera
   entry says so).

Randomness comes only from the generator passed in (one per scene, camera and frame).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..spec.sensors import LensSpec


def bloom(rgb: np.ndarray, strength: float, threshold: float, sigma_fraction: float) -> np.ndarray:
    if strength <= 0:
        return rgb
    h, w = rgb.shape[:2]
    excess = np.clip(rgb - threshold, 0.0, None).astype(np.float32)
    sigma = max(sigma_fraction * math.hypot(w, h), 1e-3)
    glow = cv2.GaussianBlur(excess, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    return rgb + strength * glow


def sensor(rgb: np.ndarray, lens: LensSpec, rng: np.random.Generator) -> np.ndarray:
    """Steps 1-5 of the module docstring on a linear rgb image (H, W, 3); returns float32."""
    x = np.asarray(rgb, dtype=np.float64)
    x = bloom(x, lens.bloom, lens.bloom_threshold, lens.bloom_sigma)
    x = x * 2.0**lens.exposure
    if lens.full_well is not None:
        electrons = rng.poisson(np.clip(x, 0.0, None) * lens.full_well).astype(np.float64)
        if lens.read_noise > 0:
            electrons += rng.normal(0.0, lens.read_noise, x.shape)
        x = electrons / lens.full_well
    x = np.clip(x, 0.0, 1.0)
    if lens.gamma != 1.0:
        x = x ** (1.0 / lens.gamma)
    return x.astype(np.float32)


def active(lens: LensSpec) -> bool:
    """Whether :func:`sensor` changes anything beyond clipping to [0, 1]."""
    return lens.bloom > 0 or lens.exposure != 0 or lens.full_well is not None or lens.gamma != 1.0
