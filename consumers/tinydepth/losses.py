"""TinyDepth's training losses (thesis eq. 5.1-5.5).

All maps are N x 1 x H x W (or N x 2 x H x W for the two views, channel k = view C_{k+1}); every
loss is a mean over the pixels it is defined on, so the weights of the total do not depend on the
resolution (the thesis writes sums). Depth is metric (metres) throughout.

Regression losses use the *standard* definitions. The thesis (eq. 5.1, 5.2) prints them under
swapped names: its "L_Char" formula (|a| if |a| <= c else (a^2 + c^2) / 2c) is the reverse Huber
(berHu, Laina et al. 2016) and its "L_berHu" formula (sqrt(1 + (a/c)^2) - 1) is the Charbonnier /
pseudo-Huber loss. We keep the names and the constants with their proper formula: Charbonnier with
c = 2.0, berHu with c = 20 % of the batch's largest absolute error.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F

from .model import MAX_DEPTH, ToFPrior  # the prior the network corrects (trust_loss)

REGRESSION = ("l1", "l2", "charbonnier", "berhu", "rel")  # rel: |D - D*| / D*, the REL metric itself


def _masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if mask is None:
        return x.mean()
    mask = mask.to(x.dtype).expand_as(x)
    return (x * mask).sum() / mask.sum().clamp_min(1.0)


def l1(a: torch.Tensor) -> torch.Tensor:
    return a.abs()


def l2(a: torch.Tensor) -> torch.Tensor:
    return a * a


def charbonnier(a: torch.Tensor, c: float = 2.0) -> torch.Tensor:
    """Charbonnier / pseudo-Huber: sqrt(1 + (a/c)^2) - 1 (the thesis's eq. 5.2, printed as 'berHu')."""
    return torch.sqrt(1.0 + (a / c) ** 2) - 1.0


def berhu(a: torch.Tensor, c: torch.Tensor | float) -> torch.Tensor:
    """Reverse Huber: |a| for |a| <= c, (a^2 + c^2) / 2c above (the thesis's eq. 5.1, printed as 'Char')."""
    c = torch.as_tensor(c, dtype=a.dtype, device=a.device).clamp_min(1e-6)
    x = a.abs()
    return torch.where(x <= c, x, (x * x + c * c) / (2 * c))


def regression_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    valid: torch.Tensor,
    kind: str = "l2",
    berhu_fraction: float = 0.2,
    charbonnier_c: float = 2.0,
) -> torch.Tensor:
    """L_r over the valid pixels; ``target`` may hold inf/nan where ``valid`` is False."""
    if kind not in REGRESSION:
        raise ValueError(f"loss.regression: {kind!r} is not one of {REGRESSION}")
    a = pred - torch.where(valid, target, pred.detach())  # 0 (and no inf/nan) off the valid pixels
    if kind == "l1":
        e = l1(a)
    elif kind == "rel":
        e = l1(a) / torch.where(valid, target, torch.ones_like(target)).clamp_min(1e-3)
    elif kind == "l2":
        e = l2(a)
    elif kind == "charbonnier":
        e = charbonnier(a, charbonnier_c)
    else:
        c = berhu_fraction * a.detach().abs().max()  # batch-dependent, no gradient through the threshold
        e = berhu(a, c)
    return _masked_mean(e, valid)


# --- geometry: warp one view into the other with predicted depth ---------------------------------


def backproject_warp(
    src: torch.Tensor, depth_tgt: torch.Tensor, K: torch.Tensor, T_src_tgt: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``src`` resampled into the target view, and where that is defined.

    Each target pixel centre (j + 0.5, i + 0.5) with depth z is lifted to X = z K^-1 [u, v, 1],
    moved into the source camera with T_src_tgt (4x4, target camera coordinates -> source camera
    coordinates), projected with K and bilinearly sampled from ``src`` (N x C x H x W). The mask
    is False where the point lands behind the source camera or outside its image.
    K is N x 3 x 3 (or 3 x 3), T_src_tgt N x 4 x 4; depth_tgt N x 1 x H x W.
    """
    n, _, h, w = src.shape
    dtype, dev = depth_tgt.dtype, depth_tgt.device
    K = K.to(dtype).expand(n, 3, 3)
    T = T_src_tgt.to(dtype).expand(n, 4, 4)
    v, u = torch.meshgrid(
        torch.arange(h, dtype=dtype, device=dev) + 0.5, torch.arange(w, dtype=dtype, device=dev) + 0.5, indexing="ij"
    )
    pix = torch.stack([u, v, torch.ones_like(u)], 0).reshape(1, 3, -1)  # 1 x 3 x HW
    rays = torch.linalg.solve(K, pix.expand(n, 3, h * w))  # N x 3 x HW
    X = rays * depth_tgt.reshape(n, 1, -1)
    Xs = T[:, :3, :3] @ X + T[:, :3, 3:]
    z = Xs[:, 2:3]
    p = K @ Xs
    zs = z.clamp_min(1e-6)
    us, vs = p[:, 0] / zs[:, 0], p[:, 1] / zs[:, 0]
    grid = torch.stack([2 * us / w - 1, 2 * vs / h - 1], -1).reshape(n, h, w, 2)  # align_corners=False
    warped = F.grid_sample(src, grid, mode="bilinear", padding_mode="border", align_corners=False)
    inside = (z[:, 0] > 1e-3) & (us >= 0) & (us <= w) & (vs >= 0) & (vs <= h)
    return warped, inside.reshape(n, 1, h, w)


def ssim(x: torch.Tensor, y: torch.Tensor, c1: float = 0.01**2, c2: float = 0.03**2) -> torch.Tensor:
    """Per-pixel SSIM over 3x3 windows (Godard et al.'s form used in self-supervised depth)."""
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mx, my = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sx = F.avg_pool2d(x * x, 3, 1) - mx * mx
    sy = F.avg_pool2d(y * y, 3, 1) - my * my
    sxy = F.avg_pool2d(x * y, 3, 1) - mx * my
    return ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sx + sy + c2))


def photometric_ssim_loss(
    img_tgt: torch.Tensor,
    img_src: torch.Tensor,
    depth_tgt: torch.Tensor,
    K: torch.Tensor,
    T_src_tgt: torch.Tensor,
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """(1 - SSIM) / 2 between the target image and the source image warped into it by the target depth."""
    warped, inside = backproject_warp(img_src, depth_tgt, K, T_src_tgt)
    d = ((1 - ssim(img_tgt, warped)) / 2).clamp(0, 1).mean(1, keepdim=True)
    mask = inside if valid is None else inside & valid
    return _masked_mean(d, mask)


def forward_backward_loss(pred: torch.Tensor, pred_swapped: torch.Tensor) -> torch.Tensor:
    """Eq. 5.3: ``pred`` from (C1, C2), ``pred_swapped`` from (C2, C1) (its channel 0 is C2's depth)."""
    return (pred[:, 0] - pred_swapped[:, 1]).abs().mean() + (pred[:, 1] - pred_swapped[:, 0]).abs().mean()


def edge_aware_smoothness(depth: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Eq. 5.4: |dD| (1 - |dI|) in x and y, I the grey image in [0, 1] (so the weight stays in [0, 1])."""
    grey = image.mean(1, keepdim=True)
    dx_d = (depth[..., :, 1:] - depth[..., :, :-1]).abs()
    dy_d = (depth[..., 1:, :] - depth[..., :-1, :]).abs()
    wx = 1 - (grey[..., :, 1:] - grey[..., :, :-1]).abs().clamp(0, 1)
    wy = 1 - (grey[..., 1:, :] - grey[..., :-1, :]).abs().clamp(0, 1)
    return (dx_d * wx).mean() + (dy_d * wy).mean()


@dataclass(frozen=True)
class LossConfig:
    regression: str = "l2"
    w_regression: float = 0.8
    w_ssim: float = 0.2
    w_fb: float = 0.2
    w_edge: float = 0.01
    berhu_fraction: float = 0.2
    charbonnier_c: float = 2.0
    w_trust: float = 0.0  # weight of the prior-trust term (trust_loss); 0: the thesis's eq. 5.5

    def __post_init__(self):
        if self.regression not in REGRESSION:
            raise ValueError(f"loss.regression: {self.regression!r} is not one of {REGRESSION}")

    def to_dict(self) -> dict:
        return asdict(self)


def trust_loss(pred: torch.Tensor, prior: torch.Tensor, depth: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean of relu(|D - D*| - |D0 - D*|) / D*: the relative error the network adds on top of its ToF prior D0
    (the input's smoothed reading, model.ToFPrior), zero wherever it is at least as close as the prior. Where
    the prior is right this is the whole (REL-like) error, so the term teaches the network to keep a
    trustworthy reading and to move away from it only where it is wrong (a noisy, stale or missing zone, a
    depth edge); relative, so near surfaces count as much as far ones."""
    excess = F.relu((pred - depth).abs() - (prior - depth).abs())
    return _masked_mean(excess / depth.clamp_min(1e-3), valid)


def total_loss(
    pred: torch.Tensor, pred_swapped: torch.Tensor | None, batch: dict, cfg: LossConfig = LossConfig()
) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 5.5 on a batch from :mod:`tinydepth.data`: ``rgb`` N x 2 x 3 x H x W, ``depth``/``valid``
    N x 2 x H x W, ``K`` N x 3 x 3, ``T_2_1``/``T_1_2`` N x 4 x 4. Returns the total and its parts."""
    depth, valid, rgb = batch["depth"], batch["valid"], batch["rgb"]
    parts = {"regression": regression_loss(pred, depth, valid, cfg.regression, cfg.berhu_fraction, cfg.charbonnier_c)}
    zero = pred.new_zeros(())
    if cfg.w_ssim:
        parts["ssim"] = 0.5 * (
            photometric_ssim_loss(rgb[:, 0], rgb[:, 1], pred[:, 0:1], batch["K"], batch["T_2_1"])
            + photometric_ssim_loss(rgb[:, 1], rgb[:, 0], pred[:, 1:2], batch["K"], batch["T_1_2"])
        )
    else:
        parts["ssim"] = zero
    parts["fb"] = forward_backward_loss(pred, pred_swapped) if (cfg.w_fb and pred_swapped is not None) else zero
    parts["edge"] = (
        0.5 * (edge_aware_smoothness(pred[:, 0:1], rgb[:, 0]) + edge_aware_smoothness(pred[:, 1:2], rgb[:, 1]))
        if cfg.w_edge
        else zero
    )
    if cfg.w_trust:
        parts["trust"] = trust_loss(pred, ToFPrior(MAX_DEPTH)(batch["input"][:, 6:8]), depth, valid)
    total = (
        cfg.w_regression * parts["regression"]
        + cfg.w_ssim * parts["ssim"]
        + cfg.w_fb * parts["fb"]
        + cfg.w_edge * parts["edge"]
        + cfg.w_trust * parts.get("trust", zero)
    )
    return total, {k: float(v.detach()) for k, v in parts.items()} | {"total": float(total.detach())}
