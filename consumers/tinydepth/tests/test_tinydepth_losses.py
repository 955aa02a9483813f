"""TinyDepth losses against hand-computed values and closed-form geometry, plus a one-batch overfit."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from tinydepth.losses import (
    LossConfig,
    backproject_warp,
    edge_aware_smoothness,
    forward_backward_loss,
    photometric_ssim_loss,
    regression_loss,
    ssim,
    total_loss,
)
from tinydepth.model import ModelConfig, TinyDepth, swap_views

A = torch.tensor([0.5, -1.0, 3.0, -4.0]).view(1, 1, 1, 4)  # pred - target
TARGET = torch.full_like(A, 2.0)
VALID = torch.ones_like(A, dtype=torch.bool)


@pytest.mark.parametrize(
    "kind,expected",
    [
        ("l1", (0.5 + 1 + 3 + 4) / 4),
        ("l2", (0.25 + 1 + 9 + 16) / 4),
        # sqrt(1 + (a/2)^2) - 1
        ("charbonnier", (math.sqrt(1.0625) - 1 + math.sqrt(1.25) - 1 + math.sqrt(3.25) - 1 + math.sqrt(5) - 1) / 4),
        # c = 0.2 * 4 = 0.8: 0.5 | (1 + .64)/1.6 | (9 + .64)/1.6 | (16 + .64)/1.6
        ("berhu", (0.5 + 1.025 + 6.025 + 10.4) / 4),
    ],
)
def test_regression_losses_hand_computed(kind, expected):
    assert regression_loss(TARGET + A, TARGET, VALID, kind).item() == pytest.approx(expected, rel=1e-6)


def test_regression_ignores_invalid_pixels_and_their_inf():
    target = torch.tensor([2.0, 2.0, float("inf"), float("nan")]).view(1, 1, 1, 4)
    valid = torch.isfinite(target)
    pred = torch.tensor([2.5, 1.0, 1.0, 1.0]).view(1, 1, 1, 4).requires_grad_()
    loss = regression_loss(pred, target, valid, "l2")
    assert loss.item() == pytest.approx((0.25 + 1.0) / 2)
    loss.backward()
    assert torch.allclose(pred.grad.flatten(), torch.tensor([0.5, -1.0, 0.0, 0.0]))  # d/dp mean (p - t)^2
    with pytest.raises(ValueError, match="regression"):
        regression_loss(pred, target, valid, "huber")


def test_forward_backward_hand_computed():
    pred = torch.tensor([1.0, 2.0]).view(1, 2, 1, 1)  # D_C1, D_C2 from (C1, C2)
    swapped = torch.tensor([2.5, 0.5]).view(1, 2, 1, 1)  # D'_C2, D'_C1 from (C2, C1)
    assert forward_backward_loss(pred, swapped).item() == pytest.approx(abs(1 - 0.5) + abs(2 - 2.5))


def test_edge_aware_smoothness_hand_computed():
    depth = torch.tensor([[0.0, 1.0], [2.0, 4.0]]).view(1, 1, 2, 2)
    grey = torch.tensor([[0.0, 0.5], [0.0, 0.0]]).view(1, 1, 2, 2)
    image = grey.expand(1, 3, 2, 2)
    # x: rows |1-0|*(1-.5), |4-2|*(1-0) -> mean 1.25; y: cols |2-0|*1, |4-1|*(1-.5) -> mean 1.75
    assert edge_aware_smoothness(depth, image).item() == pytest.approx(3.0)


def _plane_pair(h=24, w=32, z=2.0, shift=2, seed=0):
    """A textured fronto-parallel plane at depth z seen by two cameras `shift` px apart along x."""
    g = torch.Generator().manual_seed(seed)
    f = 40.0
    K = torch.tensor([[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]], dtype=torch.float64)
    T = torch.eye(4, dtype=torch.float64)
    T[0, 3] = shift * z / f  # X2 = X1 + t  ->  u2 = u1 + f t / z
    tex = F.avg_pool2d(torch.rand(1, 3, h + 4, w + 4 + shift, generator=g, dtype=torch.float64), 3, 1, 1)
    img1 = tex[..., 2 : 2 + h, 2 : 2 + w]
    img2 = tex[..., 2 : 2 + h, 2 - shift : 2 - shift + w]  # img2(u + shift) = img1(u)
    return img1, img2, K, T, z


def test_warp_matches_closed_form_shift():
    img1, img2, K, T, z = _plane_pair()
    warped, inside = backproject_warp(img2, torch.full((1, 1, 24, 32), z, dtype=torch.float64), K, T)
    w = 32
    assert inside[..., : w - 2].all() and not inside[..., w - 2 :].any()  # u + 2 leaves the image
    assert torch.allclose(warped[..., : w - 2], img1[..., : w - 2], atol=1e-10)


def test_ssim_identity_and_photometric_loss_zero_at_true_depth():
    img1, img2, K, T, z = _plane_pair()
    assert torch.allclose(ssim(img1, img1), torch.ones_like(img1))
    valid = torch.zeros(1, 1, 24, 32, dtype=torch.bool)
    valid[..., 1:-1, 1:-4] = True  # 3x3 windows that stay inside the warped region
    true = photometric_ssim_loss(img1, img2, torch.full((1, 1, 24, 32), z, dtype=torch.float64), K, T, valid)
    wrong = photometric_ssim_loss(img1, img2, torch.full((1, 1, 24, 32), 1.2 * z, dtype=torch.float64), K, T, valid)
    assert true.item() == pytest.approx(0.0, abs=1e-9)
    assert wrong.item() > 0.01


def test_photometric_loss_recovers_plane_depth():
    img1, img2, K, T, z = _plane_pair(shift=2, seed=3)
    log_d = torch.tensor(math.log(2.3), dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([log_d], lr=0.02)
    for _ in range(150):
        opt.zero_grad()
        loss = photometric_ssim_loss(img1, img2, log_d.exp().expand(1, 1, 24, 32), K, T)
        loss.backward()
        opt.step()
    assert log_d.exp().item() == pytest.approx(z, rel=0.03)


def _batch(n=2, h=32, w=32):
    g = torch.Generator().manual_seed(0)
    rgb = torch.rand(n, 2, 3, h, w, generator=g)
    yy, xx = torch.meshgrid(torch.linspace(0, 1, h), torch.linspace(0, 1, w), indexing="ij")
    depth = (1.0 + xx + 0.5 * yy).expand(n, 2, h, w).clone()
    depth[:, :, 8:16, 8:16] = 0.8
    depth[:, 1] += 0.1
    valid = torch.ones_like(depth, dtype=torch.bool)
    valid[:, :, 0] = False
    depth[:, :, 0] = float("inf")
    K = torch.tensor([[30.0, 0, w / 2], [0, 30.0, h / 2], [0, 0, 1]]).expand(n, 3, 3)
    T = torch.eye(4).expand(n, 4, 4).clone()
    T[:, 0, 3] = 0.05
    Ti = torch.linalg.inv(T)
    l5 = torch.where(valid, depth, torch.zeros_like(depth))
    x = torch.cat([rgb[:, 0], rgb[:, 1], l5], 1)
    return x, {"rgb": rgb, "depth": depth, "valid": valid, "K": K, "T_2_1": T, "T_1_2": Ti}


def test_total_loss_weights_and_gradient():
    x, batch = _batch()
    pred = torch.full((2, 2, 32, 32), 1.5, requires_grad=True)
    cfg = LossConfig(w_regression=1.0, w_ssim=0.0, w_fb=0.0, w_edge=0.0)
    total, parts = total_loss(pred, pred, batch, cfg)
    assert parts["total"] == pytest.approx(parts["regression"])
    full, parts = total_loss(pred, pred.flip(1), batch)
    expected = 0.8 * parts["regression"] + 0.2 * parts["ssim"] + 0.2 * parts["fb"] + 0.01 * parts["edge"]
    assert parts["total"] == pytest.approx(expected, rel=1e-6)
    full.backward()
    assert torch.isfinite(pred.grad).all() and pred.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="regression"):
        LossConfig(regression="l3")


def test_tiny_model_overfits_one_batch():
    torch.manual_seed(0)
    x, batch = _batch()
    model = TinyDepth(ModelConfig(widths=(8, 16, 16), blocks=(1, 1), slow_levels=1))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-2)
    cfg = LossConfig(w_ssim=0.0)  # random textures are not photometrically consistent views
    losses = []
    for _ in range(150):
        opt.zero_grad()
        pred = model(x)
        loss, _ = total_loss(pred, model(swap_views(x)), batch, cfg)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])
