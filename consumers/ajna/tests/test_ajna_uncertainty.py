"""The generalized loss (eq. 2.5-2.6): each preset's optimum Υ for a fixed error, found by training one Υ,
equals the closed form derived from its first-order condition; gradients stay finite at the limits; the
Υ -> standard deviation conversion recovers the spread of errors drawn with a known sigma."""

import math

import numpy as np
import pytest
import torch
from scipy.optimize import brentq
from scipy.special import expit

from ajna.uncertainty import PRESETS, GeneralizedLoss, huber, make_loss


def trained_a(loss: GeneralizedLoss, error: float | torch.Tensor, start: float = 0.0) -> float:
    """Minimise the loss over a single Υ (both channels share the error) and return the table's a."""
    e = torch.as_tensor(error, dtype=torch.float64).reshape(-1, 1, 1, 1).expand(-1, 2, 1, 1)
    target = torch.zeros_like(e)
    ups = torch.full((1, 2, 1, 1), start, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS(
        [ups], lr=1.0, max_iter=500, tolerance_grad=1e-12, tolerance_change=1e-14, line_search_fn="strong_wolfe"
    )

    def closure():
        opt.zero_grad()
        value, _ = loss(e, target, ups.expand(e.shape[0], 2, 1, 1))
        value.backward()
        return value

    for _ in range(5):
        opt.step(closure)
    return float(loss.param(ups.detach())[0, 0])


@pytest.mark.parametrize("e", [0.05, 0.7, 3.0, 25.0])
def test_ajna_optimum_is_softplus_sqrt_error(e):
    # |e| / sp(a) + λ sp(a): d/d sp = -|e|/sp² + λ = 0  ->  sp(a) = sqrt(|e| / λ)
    for lam in (1.0, 0.5):
        a = trained_a(PRESETS["ajna"](eps=0.0, lam=lam), e)
        assert math.log1p(math.exp(a)) == pytest.approx(math.sqrt(e / lam), rel=1e-5)
    # with eq. 2.20's eps = 1e-3 inside h the optimum moves by O(eps)
    a = trained_a(make_loss("ajna"), e)
    assert math.log1p(math.exp(a)) == pytest.approx(math.sqrt(e), rel=5e-3)


@pytest.mark.parametrize("e", [0.05, 0.7, 3.0, 25.0])
def test_kendall_and_ilg_optima(e):
    # e²/a² + λ log a²  ->  a² = e²/λ ;  |e|/a + λ log a  ->  a = |e|/λ
    assert trained_a(make_loss("kendall"), e) ** 2 == pytest.approx(e * e, rel=1e-5)
    assert trained_a(make_loss("kendall", lam=2.0), e) ** 2 == pytest.approx(e * e / 2, rel=1e-5)
    assert trained_a(make_loss("ilg"), e) == pytest.approx(e, rel=1e-5)
    assert trained_a(make_loss("ilg", lam=0.5), e) == pytest.approx(e / 0.5, rel=1e-5)


@pytest.mark.parametrize("e", [0.3, 0.9, 2.0, 10.0])
def test_huber_optimum(e):
    # H(e)/a² + λ log a²  ->  a² = H(e)/λ (λ = 2 in Table 2.1), both in the quadratic and the linear regime
    h = float(huber(torch.tensor(e), torch.tensor(0.0)))
    assert h == pytest.approx(0.5 * e * e if e < 1 else e - 0.5)
    assert trained_a(make_loss("huber"), e) ** 2 == pytest.approx(h / 2.0, rel=1e-5)


@pytest.mark.parametrize("theta", [0.02, 0.1, 0.4, 1.0])
def test_normals_optimum(theta):
    # κθ + log(1 + e^{-πκ}) - log(1 + κ²), κ = -a: no closed form; the optimum solves the first-order
    # condition θ = π σ(-πκ) + 2κ/(1 + κ²), which has one root for θ < π/2
    def foc(k):
        return theta - math.pi * expit(-math.pi * k) - 2 * k / (1 + k * k)

    kappa = brentq(foc, 1e-9, 1e6)
    u = torch.tensor(math.tan(theta))  # a flow (u, 0) vs (0, 0) has angle atan(u) between (u, 0, 1) and (0, 0, 1)
    loss = make_loss("normals")
    pred = torch.stack([u, torch.tensor(0.0)]).reshape(1, 2, 1, 1).double()
    ups = torch.zeros(1, 2, 1, 1, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS(
        [ups], max_iter=500, tolerance_grad=1e-12, tolerance_change=1e-14, line_search_fn="strong_wolfe"
    )

    def closure():
        opt.zero_grad()
        value, _ = loss(pred, torch.zeros_like(pred), ups)
        value.backward()
        return value

    for _ in range(5):
        opt.step(closure)
    assert float(-loss.param(ups.detach())[0, 0]) == pytest.approx(kappa, rel=1e-4)
    if theta <= 0.1:
        assert kappa == pytest.approx(2 / theta, rel=0.1)  # the small-angle closed form


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_gradients_finite_at_the_limits(name):
    loss = make_loss(name)
    for ups_value in (-30.0, -10.0, 0.0, 10.0, 30.0):
        for e in (0.0, 1e-6, 1.0, 1e3):
            pred = torch.full((1, 2, 2, 2), e, requires_grad=True)
            ups = torch.full((1, 2, 2, 2), ups_value, requires_grad=True)
            value, _ = loss(pred, torch.zeros(1, 2, 2, 2), ups)
            value.backward()
            assert torch.isfinite(value), (name, ups_value, e)
            assert torch.isfinite(pred.grad).all() and torch.isfinite(ups.grad).all(), (name, ups_value, e)


@pytest.mark.parametrize(
    "name,draw", [("kendall", "normal"), ("huber", "normal"), ("ilg", "laplace"), ("ajna", "laplace")]
)
def test_std_recovers_sigma(name, draw):
    """One Υ trained on errors of known standard deviation converts back to that deviation."""
    sigma = 0.3 if name == "huber" else 2.0  # huber: its quadratic regime
    rng = np.random.default_rng(0)
    e = rng.normal(0, sigma, 20000) if draw == "normal" else rng.laplace(0, sigma / math.sqrt(2), 20000)
    loss = make_loss(name)
    a = trained_a(loss, torch.from_numpy(np.abs(e)))
    std = float(loss.sigma(torch.tensor(a, dtype=torch.float64), loss.lam))
    assert std == pytest.approx(sigma, rel=0.05 if name != "huber" else 0.1)


def test_mask_excludes_pixels_and_unknown_preset():
    loss = make_loss("ajna")
    pred, ups = torch.zeros(1, 2, 1, 2), torch.zeros(1, 2, 1, 2)
    target = torch.tensor([[[[0.0, 100.0]], [[0.0, 100.0]]]])
    clean, _ = loss(pred, target[..., :1], ups[..., :1])
    masked, _ = loss(pred, target, ups, torch.tensor([[[True, False]]]))
    assert float(masked) == pytest.approx(float(clean))
    with pytest.raises(ValueError, match="unknown preset"):
        make_loss("nope")
