"""Training augmentations of a view pair (thesis §5.2.2), identical on both views, with geometry kept exact.

A pair is a :class:`Pair` of two views of one camera: display-referred RGB in [0, 1], metric depth,
the two 8x8 ToF readings with their validity, the image's zone map (which zone each pixel looks
through, -1 outside the ToF's field of view), the shared intrinsics K and the relative pose T_2_1
(view-1 camera coordinates -> view-2). Every geometric change is applied to K and T_2_1 too, so the
photometric loss can still warp one view into the other:

- crop (random size and place, square) rescaled to ``size``: K follows the crop and the zoom;
- scale s in [1, 1.2]: an extra zoom by s with depth, ToF values and baseline divided by s -- the
  world shrunk by 1/s seen through an s-times longer lens, which is exactly consistent;
- horizontal flip: u -> W - u, i.e. x -> -x in the camera frame, so cx -> W - cx and T -> F T F;
- colour jitter (brightness, contrast, saturation, each a factor in [0.8, 1.2]);
- ToF: Gaussian noise per zone with sigma drawn from {0.4, 0.8, 1.2} m, or (p = 0.1) no signal at all.

The ToF image fed to the network is painted *after* the noise, so the noise is one draw per zone,
as on the sensor, not per pixel.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import torch
import torch.nn.functional as F

# Mirror of the camera frame's x axis: conjugating a pose with it expresses it in the flipped cameras.
FLIP_X = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=torch.float64))


@dataclass
class Pair:
    rgb: torch.Tensor  # 2 x 3 x H x W, display-referred [0, 1]
    depth: torch.Tensor  # 2 x H x W, metres, inf/nan where no surface
    l5: torch.Tensor  # 2 x Z x Z, metres (0 where invalid)
    l5_valid: torch.Tensor  # 2 x Z x Z bool
    zones: torch.Tensor  # H x W int64, zone index row * Z + col, -1 outside the ToF fov
    K: torch.Tensor  # 3 x 3 (both views: one camera)
    T_2_1: torch.Tensor  # 4 x 4, view-1 camera coordinates -> view-2

    @property
    def size(self) -> tuple[int, int]:
        return int(self.rgb.shape[-2]), int(self.rgb.shape[-1])


@dataclass(frozen=True)
class AugmentConfig:
    size: int = 320
    crop_min: float = 0.6  # smallest crop side, as a fraction of the image's shorter side
    scale: tuple[float, float] = (1.0, 1.2)
    jitter: tuple[float, float] = (0.8, 1.2)
    flip_p: float = 0.5
    l5_sigmas: tuple[float, ...] = (0.4, 0.8, 1.2)
    l5_noise_p: float = 1.0  # probability a pair gets ToF noise at all (thesis: always)
    l5_drop_p: float = 0.1
    max_depth: float = 4.0

    def to_dict(self) -> dict:
        return asdict(self)


def paint(values: torch.Tensor, valid: torch.Tensor, zones: torch.Tensor) -> torch.Tensor:
    """The upsampled ToF image: each valid zone's value over its pixels, 0 elsewhere. values: V x Z x Z."""
    v = torch.where(valid, values, torch.zeros_like(values)).reshape(values.shape[0], -1)
    flat = torch.cat([v, v.new_zeros(v.shape[0], 1)], 1)
    idx = torch.where(zones >= 0, zones, torch.full_like(zones, flat.shape[1] - 1))
    return flat[:, idx]


def crop_resize(p: Pair, x0: int, y0: int, side: int, size: int) -> Pair:
    """The square [x0, x0 + side) x [y0, y0 + side) of both views resampled to size x size.

    RGB bilinear (antialiased when shrinking), depth and zone map nearest (no blending across depth
    edges); with pixel centres at +0.5 the new intrinsics are exact: u' = (u - x0) * size / side.
    """
    h, w = p.size
    if not (0 <= x0 and 0 <= y0 and side >= 1 and x0 + side <= w and y0 + side <= h):
        raise ValueError(f"crop {side}px at ({x0}, {y0}) does not fit a {w}x{h} image")
    sl = (slice(y0, y0 + side), slice(x0, x0 + side))
    rgb = F.interpolate(
        p.rgb[..., sl[0], sl[1]], size=(size, size), mode="bilinear", align_corners=False, antialias=side > size
    )
    depth = F.interpolate(p.depth[:, None, sl[0], sl[1]], size=(size, size), mode="nearest-exact")[:, 0]
    zones = F.interpolate(p.zones[None, None, sl[0], sl[1]].double(), size=(size, size), mode="nearest-exact")[
        0, 0
    ].long()
    k = size / side
    K = p.K.clone()
    K[0, 0] *= k
    K[1, 1] *= k
    K[0, 2] = (K[0, 2] - x0) * k
    K[1, 2] = (K[1, 2] - y0) * k
    return replace(p, rgb=rgb, depth=depth, zones=zones, K=K)


def center_crop(p: Pair, size: int) -> Pair:
    """The largest centred square, resampled to size x size (evaluation and prediction)."""
    h, w = p.size
    side = min(h, w)
    return crop_resize(p, (w - side) // 2, (h - side) // 2, side, size)


def flip(p: Pair) -> Pair:
    h, w = p.size
    K = p.K.clone()
    K[0, 2] = w - K[0, 2]
    F4 = FLIP_X.to(p.T_2_1.dtype)
    # The ToF is mirrored with the camera: its column c becomes Z - 1 - c, in the grid and in the zone map.
    z = p.l5.shape[-1]
    zones = torch.where(p.zones >= 0, (p.zones // z) * z + (z - 1 - p.zones % z), p.zones).flip(-1)
    return replace(
        p,
        rgb=p.rgb.flip(-1),
        depth=p.depth.flip(-1),
        zones=zones,
        K=K,
        T_2_1=F4 @ p.T_2_1 @ F4,
        l5=p.l5.flip(-1),
        l5_valid=p.l5_valid.flip(-1),
    )


def rescale_world(p: Pair, s: float) -> Pair:
    """Depth, ToF values and baseline divided by s (the world shrunk by 1/s)."""
    T = p.T_2_1.clone()
    T[:3, 3] /= s
    return replace(p, depth=p.depth / s, l5=p.l5 / s, T_2_1=T)


def _grey(rgb: torch.Tensor) -> torch.Tensor:
    return (0.299 * rgb[:, 0] + 0.587 * rgb[:, 1] + 0.114 * rgb[:, 2])[:, None]


def color_jitter(rgb: torch.Tensor, brightness: float, contrast: float, saturation: float) -> torch.Tensor:
    """torchvision's definitions (brightness scales, contrast blends with the mean grey, saturation with
    the per-pixel grey), applied in that order with the same factors to every view, clipped to [0, 1]."""
    x = (rgb * brightness).clamp(0, 1)
    mean = _grey(x).mean(dim=(1, 2, 3), keepdim=True)
    x = (mean + (x - mean) * contrast).clamp(0, 1)
    g = _grey(x)
    return (g + (x - g) * saturation).clamp(0, 1)


def augment(p: Pair, cfg: AugmentConfig, rng: np.random.Generator) -> Pair:
    """One random draw of the training augmentations; the draws come from ``rng`` in a fixed order."""
    h, w = p.size
    s = float(rng.uniform(*cfg.scale))
    frac = float(rng.uniform(cfg.crop_min, 1.0))
    side = max(1, int(round(frac * min(h, w) / s)))
    x0 = int(rng.integers(0, w - side + 1))
    y0 = int(rng.integers(0, h - side + 1))
    do_flip = bool(rng.random() < cfg.flip_p)
    b, c, sat = (float(rng.uniform(*cfg.jitter)) for _ in range(3))
    drop = bool(rng.random() < cfg.l5_drop_p)
    noisy = bool(rng.random() < cfg.l5_noise_p)
    sigma = float(rng.choice(cfg.l5_sigmas)) if cfg.l5_sigmas else 0.0
    noise = torch.from_numpy(rng.standard_normal(tuple(p.l5.shape))).to(p.l5.dtype)

    p = crop_resize(p, x0, y0, side, cfg.size)
    p = rescale_world(p, s)
    if do_flip:
        p = flip(p)
    p = replace(p, rgb=color_jitter(p.rgb, b, c, sat))
    return _apply_tof_noise(p, drop, noisy, sigma, noise, cfg.max_depth)


def _apply_tof_noise(p: Pair, drop: bool, noisy: bool, sigma: float, noise: torch.Tensor, max_depth: float) -> Pair:
    if drop:
        return replace(p, l5=torch.zeros_like(p.l5), l5_valid=torch.zeros_like(p.l5_valid))
    if noisy and sigma > 0:
        return replace(p, l5=torch.where(p.l5_valid, (p.l5 + sigma * noise).clamp(0, max_depth), p.l5))
    return p


def tof_noise(p: Pair, cfg: AugmentConfig, rng: np.random.Generator) -> Pair:
    """Only the ToF part of :func:`augment` (same draws, same model): the realistic sensor for evaluation.

    The thesis evaluates with the L5 as it is (noisy, sometimes silent); our simulated L5 is exact, so
    ``tinydepth eval --l5-noise thesis`` applies this to every pair -- one draw per pair from
    ``default_rng([noise_seed, index])``, seen identically by the network and the L5-only baseline."""
    drop = bool(rng.random() < cfg.l5_drop_p)
    noisy = bool(rng.random() < cfg.l5_noise_p)
    sigma = float(rng.choice(cfg.l5_sigmas)) if cfg.l5_sigmas else 0.0
    noise = torch.from_numpy(rng.standard_normal(tuple(p.l5.shape))).to(p.l5.dtype)
    return _apply_tof_noise(p, drop, noisy, sigma, noise, cfg.max_depth)
