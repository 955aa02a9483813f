"""The generalized heteroscedastic uncertainty loss of the thesis (eq. 2.5-2.6) and the rows of its Table 2.1.

    argmin_{ỹ, Υ}  E[ h(a) f(ŷ, ỹ) ] + λ E[ g(a) ],     a = param(Υ)

``f`` is the distance between the label ŷ and the prediction ỹ, ``h`` attenuates it where the network says
it is uncertain, ``g`` (monotone, the other way round from ``h``) stops Υ from running off to infinity.
``Υ`` is the network's raw uncertainty output (channels 2-3 of :class:`ajna.model.Ajna`); ``param`` maps
it onto the quantity ``a`` of the table in a way that keeps a in its domain (a > 0, or a < 0 for the
surface-normal row) with finite gradients for every finite Υ. Expectations run over the pixels whose
label is valid (``flow_fw_valid``) and over the two flow components, each with its own Υ channel.

Presets (``PRESETS``; for a fixed error e, the optimum of the per-pixel loss is derived in
tests/test_uncertainty.py and checked against a trained minimum):

=========== ============ ============ ============ ===== ================= ===================================
name        f            h(a)         g(a)         λ     a = param(Υ)      a at the optimum; a -> std. dev.
=========== ============ ============ ============ ===== ================= ===================================
``ajna``    |e|          1/sp(a + ε)  sp(a)        1     Υ                 sp(a) = √(|e|/λ) (ε -> 0); Laplace
            (eq. 2.20,                                                     scale b = λ sp(a)², σ = √2 b
            ε = 1e-3)
``kendall`` e²           a⁻²          log a²       1     a² = exp(Υ)       a² = e²/λ; σ = a (λ = 1: twice the
            (Kendall-Gal)                                                  Gaussian NLL)
``ilg``     |e|          a⁻¹          log a        1     a = exp(Υ)        a = |e|/λ; Laplace b = a, σ = √2 a
            (Ilg et al.)
``huber``   Huber(e),    a⁻²          log a²       2     a² = exp(Υ)       a² = Huber(e)/λ; quadratic
            δ = 1                                                          regime σ = a √(2λ) = 2a
``normals`` angle θ of   -a           log((1+e^πa) 1     a = -sp(Υ)        κ = -a solves θ = π σ(-πκ) +
            (u, v, 1)                 /(1+a²))                             2κ/(1+κ²) (no closed form; ≈ 2/θ);
            (Bae et al.)                                                   angular σ ≈ √(2/κ) rad
=========== ============ ============ ============ ===== ================= ===================================

(sp = softplus, σ(·) = logistic.) The ``normals`` row is the von Mises-Fisher angular loss; on flow, f is
Barron's angular error between the space-time vectors (u, v, 1), one per pixel, so both Υ channels learn
the same thing. :meth:`GeneralizedLoss.std` converts Υ to a standard deviation of the error (pixels;
radians for ``normals``) for the evaluation's calibration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

Tensor = torch.Tensor
EPS_AJNA = 1e-3


def l1(pred: Tensor, target: Tensor) -> Tensor:
    return (pred - target).abs()


def l2sq(pred: Tensor, target: Tensor) -> Tensor:
    return (pred - target) ** 2


def huber(pred: Tensor, target: Tensor, delta: float = 1.0) -> Tensor:
    return F.huber_loss(pred, target, reduction="none", delta=delta)


def angular(pred: Tensor, target: Tensor) -> Tensor:
    """Angle between (u, v, 1) of prediction and label (N x 1 x H x W, radians); the cosine is clamped
    just inside [-1, 1] so that arccos keeps a finite gradient where the two agree exactly."""
    p = torch.cat([pred, torch.ones_like(pred[:, :1])], 1)
    t = torch.cat([target, torch.ones_like(target[:, :1])], 1)
    cos = (p * t).sum(1, keepdim=True) / (p.norm(dim=1, keepdim=True) * t.norm(dim=1, keepdim=True))
    return torch.arccos(cos.clamp(-1 + 1e-6, 1 - 1e-6))


@dataclass(frozen=True)
class GeneralizedLoss:
    """Eq. 2.6 with pluggable f, h, g, λ; ``param`` maps Υ to the table's a, ``std`` a to a standard deviation."""

    name: str
    f: Callable[[Tensor, Tensor], Tensor]
    h: Callable[[Tensor], Tensor]
    g: Callable[[Tensor], Tensor]
    lam: float
    param: Callable[[Tensor], Tensor]
    sigma: Callable[[Tensor, float], Tensor]
    vector: bool = False  # f compares whole flow vectors (one value per pixel), broadcast over both Υ channels

    def terms(self, pred: Tensor, target: Tensor, upsilon: Tensor) -> tuple[Tensor, Tensor]:
        """Per-element h(a) f and g(a), N x 2 x H x W."""
        a = self.param(upsilon)
        dist = self.f(pred, target)
        if self.vector:
            dist = dist.expand_as(a)
        return self.h(a) * dist, self.g(a)

    def __call__(
        self, pred: Tensor, target: Tensor, upsilon: Tensor, mask: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        """Mean over the valid pixels (``mask`` N x H x W) and both channels; returns (loss, parts)."""
        fit, reg = self.terms(pred, target, upsilon)
        w = torch.ones_like(fit) if mask is None else mask[:, None].to(fit.dtype).expand_as(fit)
        n = w.sum().clamp_min(1.0)
        fit_m, reg_m = (fit * w).sum() / n, (reg * w).sum() / n
        loss = fit_m + self.lam * reg_m
        with torch.no_grad():
            epe = ((pred - target).norm(dim=1) * w[:, 0]).sum() / w[:, 0].sum().clamp_min(1.0)
        return loss, {
            "total": float(loss.detach()),
            "fit": float(fit_m.detach()),
            "reg": float(reg_m.detach()),
            "epe": float(epe),
        }

    def std(self, upsilon: Tensor) -> Tensor:
        return self.sigma(self.param(upsilon), self.lam)


def _ajna(eps: float = EPS_AJNA, lam: float = 1.0) -> GeneralizedLoss:
    return GeneralizedLoss(
        "ajna",
        l1,
        lambda a: 1.0 / F.softplus(a + eps),
        F.softplus,
        lam,
        lambda u: u,
        lambda a, lam: math.sqrt(2.0) * lam * F.softplus(a) ** 2,
    )


def _kendall(lam: float = 1.0) -> GeneralizedLoss:
    # a² = exp(Υ): h = exp(-Υ), g = Υ, written through a to stay the table's row
    return GeneralizedLoss(
        "kendall",
        l2sq,
        lambda a: a**-2,
        lambda a: torch.log(a**2),
        lam,
        lambda u: torch.exp(0.5 * u),
        lambda a, lam: a * math.sqrt(lam),
    )


def _ilg(lam: float = 1.0) -> GeneralizedLoss:
    return GeneralizedLoss(
        "ilg", l1, lambda a: 1.0 / a, torch.log, lam, torch.exp, lambda a, lam: math.sqrt(2.0) * lam * a
    )


def _huber(lam: float = 2.0) -> GeneralizedLoss:
    return GeneralizedLoss(
        "huber",
        huber,
        lambda a: a**-2,
        lambda a: torch.log(a**2),
        lam,
        lambda u: torch.exp(0.5 * u),
        lambda a, lam: a * math.sqrt(2.0 * lam),
    )


def _normals(lam: float = 1.0) -> GeneralizedLoss:
    return GeneralizedLoss(
        "normals",
        angular,
        lambda a: -a,
        lambda a: F.softplus(math.pi * a) - torch.log1p(a**2),
        lam,
        lambda u: -F.softplus(u),
        lambda a, lam: torch.sqrt(2.0 / (-a)),
        vector=True,
    )


PRESETS: dict[str, Callable[..., GeneralizedLoss]] = {
    "ajna": _ajna,
    "kendall": _kendall,
    "ilg": _ilg,
    "huber": _huber,
    "normals": _normals,
}
DEFAULT = "ajna"


def make_loss(name: str = DEFAULT, lam: float | None = None) -> GeneralizedLoss:
    """A preset by name, optionally with another λ."""
    if name not in PRESETS:
        raise ValueError(f"loss: unknown preset {name!r} (choose from {sorted(PRESETS)})")
    return PRESETS[name]() if lam is None else PRESETS[name](lam=lam)
