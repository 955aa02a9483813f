"""TinyDepth augmentations on synthetic pairs: geometry stays exact, both views get the same draw."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from tinydepth.augment import (
    AugmentConfig,
    Pair,
    augment,
    center_crop,
    color_jitter,
    crop_resize,
    flip,
    paint,
    tof_noise,
)
from tinydepth.data import pair_to_item, regular_zones
from tinydepth.losses import backproject_warp

H, W, Z = 48, 64, 8


def _smooth_texture(h, w, seed):
    g = torch.Generator().manual_seed(seed)
    t = torch.rand(1, 3, h // 8 + 3, w // 8 + 3, generator=g, dtype=torch.float64)
    return F.interpolate(t, size=(h + 24, w + 24), mode="bicubic", align_corners=False).clamp(0, 1)


def plane_pair(z=2.0, shift=(3, 1), seed=0) -> Pair:
    """A fronto-parallel textured plane at depth z; camera 2 moved so the image shifts by `shift` px."""
    f = 50.0
    K = torch.tensor([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]], dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64)
    T[0, 3], T[1, 3] = shift[0] * z / f, shift[1] * z / f
    tex = _smooth_texture(H, W, seed)
    o = 12
    img1 = tex[0, :, o : o + H, o : o + W]
    img2 = tex[0, :, o - shift[1] : o - shift[1] + H, o - shift[0] : o - shift[0] + W]  # img2(u + shift) = img1(u)
    l5 = torch.linspace(0.5, 3.5, Z * Z, dtype=torch.float64).reshape(Z, Z)
    return Pair(
        rgb=torch.stack([img1, img2]).float(),
        depth=torch.full((2, H, W), z),
        l5=torch.stack([l5, l5 + 0.1]).float(),
        l5_valid=torch.ones(2, Z, Z, dtype=torch.bool),
        zones=regular_zones(H, W, Z),
        K=K,
        T_2_1=T,
    )


def _reprojection_error(p: Pair, T=None) -> float:
    """Mean |view1 - view2 warped into view 1| using the pair's own depth, K and pose."""
    T = p.T_2_1 if T is None else T
    warped, inside = backproject_warp(p.rgb[1:2].double(), p.depth[0:1, None].double(), p.K, T)
    inside[..., :2, :] = inside[..., -2:, :] = inside[..., :, :2] = inside[..., :, -2:] = False
    err = (warped - p.rgb[0:1].double()).abs().mean(1, keepdim=True)
    return float(err[inside].mean())


def test_unaugmented_pair_is_consistent():
    p = plane_pair()
    assert _reprojection_error(p) < 1e-6


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_augmented_geometry_stays_consistent(seed):
    # crop + zoom + scale (depth, ToF, baseline / s) + flip: the warp with the new K, T, depth still aligns
    p = plane_pair(seed=seed)
    cfg = AugmentConfig(size=40, crop_min=0.6, flip_p=0.5, jitter=(1.0, 1.0), l5_drop_p=0.0, l5_sigmas=())
    a = augment(p, cfg, np.random.default_rng(seed))
    assert a.rgb.shape == (2, 3, 40, 40) and a.depth.shape == (2, 40, 40) and a.zones.shape == (40, 40)
    good = _reprojection_error(a)
    wrong_T = a.T_2_1.clone()
    wrong_T[:3, 3] *= 1.5
    assert good < 0.01
    assert _reprojection_error(a, wrong_T) > 3 * good


def test_flip_and_crop_intrinsics_closed_form():
    p = plane_pair()
    c = crop_resize(p, x0=8, y0=4, side=40, size=20)  # zoom 0.5
    assert torch.allclose(
        c.K, torch.tensor([[25.0, 0, (32 - 8) / 2], [0, 25.0, (24 - 4) / 2], [0, 0, 1]], dtype=torch.float64)
    )
    # a linear ramp in u (value = u / W at pixel centres) is resampled to the value at the new pixel
    # centres' source positions u = x0 + (j' + 0.5) * side / size (interior pixels: no border clamping)
    u = torch.arange(W, dtype=torch.float32) + 0.5
    ramp = replace(p, rgb=(u / W).expand(2, 3, H, W).clone())
    r = crop_resize(ramp, x0=8, y0=4, side=40, size=20)
    expected = (8 + (torch.arange(20) + 0.5) * 2) / W
    assert torch.allclose(r.rgb[0, 0, 5, 2:-2], expected[2:-2], atol=1e-5)
    f = flip(p)
    assert f.K[0, 2] == W - p.K[0, 2]
    assert torch.equal(f.rgb, p.rgb.flip(-1))
    assert torch.allclose(f.T_2_1[0, 3], -p.T_2_1[0, 3])
    with pytest.raises(ValueError, match="does not fit"):
        crop_resize(p, 30, 0, 40, 20)


def test_flip_mirrors_the_tof_reading_with_the_image():
    p = plane_pair()
    f = flip(p)
    assert torch.equal(paint(f.l5, f.l5_valid, f.zones), paint(p.l5, p.l5_valid, p.zones).flip(-1))
    assert torch.equal(f.l5[:, :, 0], p.l5[:, :, -1])


def test_scale_divides_depth_tof_and_baseline():
    p = plane_pair(z=2.4)
    cfg = AugmentConfig(
        size=48, crop_min=1.0, scale=(1.2, 1.2), flip_p=0.0, jitter=(1.0, 1.0), l5_drop_p=0.0, l5_sigmas=()
    )
    a = augment(p, cfg, np.random.default_rng(0))
    assert torch.allclose(a.depth, torch.full_like(a.depth, 2.0))
    assert torch.allclose(a.l5, p.l5 / 1.2)
    assert torch.allclose(a.T_2_1[:3, 3], p.T_2_1[:3, 3] / 1.2)
    assert a.K[0, 0] == pytest.approx(p.K[0, 0] * 48 / 40)  # side = 48 / 1.2 = 40 px zoomed to 48


def test_color_jitter_definitions():
    rgb = torch.rand(2, 3, 4, 4, generator=torch.Generator().manual_seed(0)) * 0.8
    # mean + (x - mean) * 1 rounds to within an ulp of the mean, not of x: absolute tolerances (with the default
    # relative one a near-zero x failed the first check alone for 52 of 3000 random inputs; now 0 of 3000 fail)
    close = functools.partial(torch.allclose, atol=1e-6)
    assert close(color_jitter(rgb, 1.0, 1.0, 1.0), rgb)
    assert close(color_jitter(rgb, 1.2, 1.0, 1.0), (rgb * 1.2).clamp(0, 1))
    grey = color_jitter(rgb, 1.0, 1.0, 0.0)
    assert close(grey[:, 0], grey[:, 1]) and close(grey[:, 1], grey[:, 2])
    flat = color_jitter(rgb, 1.0, 0.0, 1.0)  # zero contrast: every pixel the view's mean grey
    assert close(flat, flat[..., :1, :1].expand_as(flat))


def test_tof_noise_is_per_zone_with_the_drawn_sigma():
    p = plane_pair()
    base = replace(p, l5=torch.full_like(p.l5, 2.0))
    cfg = AugmentConfig(size=64, crop_min=1.0, scale=(1.0, 1.0), flip_p=0.0, l5_drop_p=0.0, l5_sigmas=(0.4,))
    noisy = [augment(base, cfg, np.random.default_rng(s)) for s in range(40)]
    dev = torch.stack([(a.l5 - 2.0) for a in noisy])
    assert float(dev.std()) == pytest.approx(0.4, rel=0.15)
    img = paint(noisy[0].l5, noisy[0].l5_valid, noisy[0].zones)
    assert len(torch.unique(img[0])) <= Z * Z  # one value per zone, not per pixel
    dropped = augment(base, replace(cfg, l5_drop_p=1.0), np.random.default_rng(0))
    assert not dropped.l5_valid.any() and torch.count_nonzero(pair_to_item(dropped)["input"][6:]) == 0


def test_same_seed_same_augmentation_and_both_views_share_it():
    p = plane_pair()
    cfg = AugmentConfig(size=32)
    a, b = augment(p, cfg, np.random.default_rng(7)), augment(p, cfg, np.random.default_rng(7))
    assert torch.equal(a.rgb, b.rgb) and torch.equal(a.l5, b.l5) and torch.equal(a.K, b.K)
    # identical textures in both views stay identical: the two views got the same crop/flip/jitter
    same = replace(p, rgb=p.rgb[:1].expand(2, -1, -1, -1).clone())
    s = augment(same, cfg, np.random.default_rng(3))
    assert torch.equal(s.rgb[0], s.rgb[1])


def test_item_layout_and_validity():
    p = center_crop(plane_pair(z=3.0), 32)
    p.depth[0, 0, 0] = float("inf")
    p.depth[1, 0, 0] = 4.5  # beyond the 4 m range
    item = pair_to_item(p)
    assert item["input"].shape == (8, 32, 32)
    assert torch.equal(item["input"][:3], p.rgb[0]) and torch.equal(item["input"][3:6], p.rgb[1])
    assert not item["valid"][0, 0, 0] and not item["valid"][1, 0, 0] and item["valid"][0, 1, 1]
    assert torch.isfinite(item["depth"]).all()
    assert torch.allclose(item["T_1_2"].double() @ p.T_2_1, torch.eye(4, dtype=torch.float64), atol=1e-6)


def test_evaluation_tof_noise_touches_only_the_tof_and_is_reproducible():
    p = plane_pair()
    base = replace(p, l5=torch.full_like(p.l5, 2.0))
    cfg = AugmentConfig(l5_sigmas=(0.8,), l5_drop_p=0.0)
    noisy = [tof_noise(base, cfg, np.random.default_rng([5, i])) for i in range(40)]
    assert float(torch.stack([a.l5 - 2.0 for a in noisy]).std()) == pytest.approx(0.8, rel=0.15)
    a, b = tof_noise(base, cfg, np.random.default_rng([5, 0])), noisy[0]
    assert torch.equal(a.l5, b.l5)
    assert torch.equal(a.rgb, base.rgb) and torch.equal(a.depth, base.depth) and torch.equal(a.K, base.K)
    assert not torch.equal(noisy[0].l5, noisy[1].l5)
    silent = tof_noise(base, replace(cfg, l5_drop_p=1.0), np.random.default_rng(0))
    assert not silent.l5_valid.any()
    drops = sum(not tof_noise(base, AugmentConfig(), np.random.default_rng([1, i])).l5_valid.any() for i in range(400))
    assert 20 <= drops <= 60  # p = 0.1 of no signal by default
