"""TinyDepth network: shapes, sizes, the FastUpProj identity, gradients, int8 export round trip."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F

from tinydepth.augment import paint
from tinydepth.blocks import FastUpConv, UpConv, unpool2x
from tinydepth.data import regular_zones
from tinydepth.model import (
    CONFIGS,
    GATE_INIT,
    ModelConfig,
    TinyDepth,
    ToFPrior,
    ZoneFit,
    build,
    count_parameters,
    swap_views,
)
from tinydepth.quantize import export, load_exported, quantize_int8

TINY = ModelConfig(widths=(4, 8, 8), blocks=(1, 1), slow_levels=1)


def test_parameter_counts_near_the_thesis():
    # thesis Table 5.1: 15.782 M and 0.156 M
    assert count_parameters(build("tinydepth")) == 15_764_083
    assert count_parameters(build("tinydepth-s")) == 159_962
    with pytest.raises(ValueError, match="unknown model"):
        build("huge")


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_two_metric_depth_maps_in_range(name):
    torch.manual_seed(0)
    m = build(name).eval()
    x = torch.rand(2, 8, 64, 64) * torch.tensor([1.0] * 6 + [4.0] * 2).view(1, 8, 1, 1)
    with torch.no_grad():
        y = m(x)
    assert y.shape == (2, 2, 64, 64)
    assert torch.all(y > 0) and torch.all(y < 4.0)


def test_unpool_places_values_top_left():
    x = torch.arange(4.0).reshape(1, 1, 2, 2)
    u = unpool2x(x)
    expected = torch.zeros(1, 1, 4, 4)
    expected[0, 0, ::2, ::2] = x[0, 0]
    assert torch.equal(u, expected)


def test_fast_upconv_equals_unpool_then_5x5_conv():
    # Laina et al.'s identity, checked against an independent reference: zero-insertion + F.conv2d.
    torch.manual_seed(1)
    x = torch.randn(2, 3, 5, 7, dtype=torch.float64)
    w = torch.randn(4, 3, 5, 5, dtype=torch.float64)
    zero_inserted = torch.zeros(2, 3, 10, 14, dtype=torch.float64)
    zero_inserted[:, :, ::2, ::2] = x
    reference = F.conv2d(zero_inserted, w, padding=2)
    slow, fast = UpConv(3, 4).double(), FastUpConv(3, 4).double()
    with torch.no_grad():
        slow.conv.weight.copy_(w)
    fast.load_from_5x5(w)
    assert torch.allclose(slow(x), reference, atol=1e-12)
    assert torch.allclose(fast(x), reference, atol=1e-12)


def test_swap_views_exchanges_rgb_and_l5():
    x = torch.arange(8.0).view(1, 8, 1, 1)
    assert swap_views(x).flatten().tolist() == [3, 4, 5, 0, 1, 2, 7, 6]
    assert torch.equal(swap_views(swap_views(x)), x)


def test_every_parameter_gets_a_gradient():
    torch.manual_seed(0)
    m = TinyDepth(TINY)
    m(torch.rand(2, 8, 32, 32)).mean().backward()
    missing = [n for n, p in m.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert not missing
    assert all(float(p.grad.abs().sum()) > 0 for p in m.parameters())


def test_input_size_must_fit_the_stages():
    m = TinyDepth(TINY)
    assert m.multiple == 8
    with pytest.raises(RuntimeError):
        m(torch.rand(1, 8, 36, 36))  # 36 is not a multiple of 8: skip shapes disagree


@pytest.mark.parametrize("gate,zone_fit", [(False, 0.0), (True, 0.0), (False, 0.15)])
def test_int8_export_round_trip(tmp_path, gate, zone_fit):
    torch.manual_seed(0)
    m = TinyDepth(replace(CONFIGS["tinydepth-s"], gate=gate, zone_fit=zone_fit))
    m.train()
    with torch.no_grad():
        for _ in range(3):  # settle the BatchNorm statistics away from their init
            m(torch.rand(4, 8, 64, 64))
    m.eval()
    calib = [torch.rand(2, 8, 64, 64) for _ in range(3)]
    q = quantize_int8(m, calib)
    x = torch.rand(1, 8, 64, 64)
    path = tmp_path / "tinydepth-s.int8.pt"
    data = export(q, x, path)
    assert path.read_bytes() == data
    loaded = load_exported(path)
    with torch.no_grad():
        y_float, y_q, y_loaded = m(x), q(x), loaded(x)
    assert torch.equal(y_q, y_loaded)  # the file is the quantised model
    assert float((y_float - y_q).abs().mean()) < 0.05  # metres: int8 stays close to float
    assert any("quantized" in str(type(mod)).lower() for mod in q.modules())
    with torch.no_grad():
        assert loaded(torch.rand(1, 8, 128, 128)).shape == (1, 2, 128, 128)  # not tied to the trace size


def test_tof_prior_is_bilinear_between_zone_centres_and_fills_holes():
    # independent reference: bilinear interpolation of the 8x8 reading between zone centres
    g = torch.Generator().manual_seed(2)
    values = torch.rand(2, 8, 8, generator=g, dtype=torch.float64) * 3 + 0.5
    valid = torch.ones(2, 8, 8, dtype=torch.bool)
    img = paint(values, valid, regular_zones(40, 40, 8))
    prior = ToFPrior()(img[None])[0]
    ref = F.interpolate(values[None], size=(40, 40), mode="bilinear", align_corners=False)[0]
    assert torch.allclose(prior, ref, atol=1e-9)
    valid[0, 3, 4] = False  # a silent zone takes the mean of its neighbours
    flat = ToFPrior()(paint(torch.full((2, 8, 8), 2.0, dtype=torch.float64), valid, regular_zones(40, 40, 8))[None])
    assert torch.allclose(flat, torch.full_like(flat, 2.0))
    silent = ToFPrior(max_depth=4.0)(torch.zeros(1, 2, 16, 16))  # no signal at all: max_depth / 2
    assert torch.allclose(silent, torch.full_like(silent, 2.0))


def test_residual_output_corrects_the_tof_prior():
    cfg = ModelConfig(widths=(4, 8, 8), blocks=(1, 1), slow_levels=1, tof_residual=True)
    m = TinyDepth(cfg).eval()
    torch.nn.init.zeros_(m.head.weight)
    torch.nn.init.zeros_(m.head.bias)
    values = torch.linspace(0.5, 3.5, 64).reshape(1, 8, 8).expand(2, 8, 8)
    x = torch.rand(1, 8, 32, 32)
    x[0, 6:] = paint(values, torch.ones(2, 8, 8, dtype=torch.bool), regular_zones(32, 32, 8))
    with torch.no_grad():
        y = m(x)
        ref = F.interpolate(values[None], size=(32, 32), mode="bilinear", align_corners=False)[0]
        assert torch.allclose(y[0], ref, atol=1e-5)  # a zero correction gives the ToF prior back
        torch.nn.init.constant_(m.head.bias, float(torch.log(torch.tensor(2.0))))
        odds = m(x)[0] / (4.0 - m(x)[0])
        assert torch.allclose(odds, 2 * ref / (4.0 - ref), rtol=1e-4)  # r scales the depth odds by e^r
    assert count_parameters(m) == count_parameters(TinyDepth(ModelConfig(widths=(4, 8, 8), blocks=(1, 1))))
    plain = TinyDepth(ModelConfig(widths=(4, 8, 8), blocks=(1, 1))).eval()
    torch.nn.init.zeros_(plain.head.weight)
    torch.nn.init.zeros_(plain.head.bias)
    with torch.no_grad():
        assert torch.allclose(plain(x), torch.full((1, 2, 32, 32), 2.0))  # plain: max_depth * sigmoid(0)


def test_gated_residual_scales_the_correction_by_its_confidence():
    cfg = ModelConfig(widths=(4, 8, 8), blocks=(1, 1), slow_levels=1, tof_residual=True, gate=True)
    torch.manual_seed(0)
    m = TinyDepth(cfg).eval()
    assert m.head.out_channels == 4 and torch.all(m.head.weight[2:] == 0)
    assert torch.allclose(m.head.bias[2:], torch.full((2,), GATE_INIT))  # starts trusting the prior
    values = torch.linspace(0.5, 3.5, 64).reshape(1, 8, 8).expand(2, 8, 8)
    x = torch.rand(1, 8, 32, 32)
    x[0, 6:] = paint(values, torch.ones(2, 8, 8, dtype=torch.bool), regular_zones(32, 32, 8))
    ref = F.interpolate(values[None], size=(32, 32), mode="bilinear", align_corners=False)[0]
    with torch.no_grad():
        torch.nn.init.zeros_(m.head.weight)
        r = float(torch.log(torch.tensor(2.0)))
        for gate, c in ((0.0, 0.5), (-30.0, 0.0), (30.0, 1.0)):
            m.head.bias.copy_(torch.tensor([r, r, gate, gate]))
            y = m(x)[0]
            odds = y / (4.0 - y)
            assert torch.allclose(odds, 2**c * ref / (4.0 - ref), rtol=1e-4)  # D odds scaled by e^(c r)
    ungated = TinyDepth(ModelConfig(widths=(4, 8, 8), blocks=(1, 1), slow_levels=1, tof_residual=True))
    assert count_parameters(m) == count_parameters(ungated) + 2 * (4 * 9 + 1)  # two confidence channels


def _zone_image(values: torch.Tensor, size: int = 32) -> torch.Tensor:
    """1 x 2 x size x size: an 8 x 8 reading per view painted over evenly tiled zones (0 = no signal)."""
    return paint(values, values > 0, regular_zones(size, size, 8))[None]


def test_zone_fit_pins_each_zone_to_an_exact_reading_and_keeps_the_structure_inside():
    # the truth: fronto-parallel zones at the reading's depth, with a step inside every zone (the near half
    # is the strongest return: the reading reports it); the network has the structure but every level x 1.3
    values = torch.full((2, 8, 8), 0.8, dtype=torch.float64)  # one level: the bilinear field is exactly that
    tof = _zone_image(values)
    truth = tof.clone()
    truth[..., 1::4, :] *= 1.6  # a far row in every zone (4 px zones): within-zone structure
    net = truth * 1.3
    out = ZoneFit(kappa=100.0)(net, tof)
    assert torch.allclose(out, truth, rtol=1e-4)  # the level follows the reading, the step is kept
    assert torch.allclose(out[..., 1::4, :] / out[..., 0::4, :], torch.full_like(out[..., 0::4, :], 1.6))
    # trust falls with the disagreement: kappa 0.15 against a 2x contradiction moves the level by ~3 %
    far = ZoneFit(kappa=0.15)(truth * 2.0, tof)
    assert torch.all((far / (truth * 2.0)).log().abs() < 0.035)
    d = float(torch.log(torch.tensor(1.3)))  # 1.3x: moved by alpha = k² / (k² + d²) of the way
    left = (ZoneFit(kappa=0.15)(net, tof) / truth).log()
    assert torch.allclose(left, torch.full_like(left, d * (1 - 0.15**2 / (0.15**2 + d**2))), atol=2e-3)


def test_zone_fit_leaves_zones_without_a_reading_to_the_network():
    net = torch.rand(1, 2, 32, 32, dtype=torch.float64) + 1.0
    assert torch.equal(ZoneFit(kappa=1.0)(net, torch.zeros_like(net)), net.clamp(1e-3, 4.0))
    values = torch.full((2, 8, 8), 2.0, dtype=torch.float64)
    values[:, :, 4:] = 0.0  # the right half silent
    out = ZoneFit(kappa=100.0)(torch.full_like(net, 2.5), _zone_image(values))
    assert torch.allclose(out[..., :, :12], torch.full_like(out[..., :, :12], 2.0))  # pinned, away from the border
    # a silent zone next to the valid ones takes their correction (normalised), far from them the network's
    assert torch.allclose(out[..., :, 16:18], torch.full_like(out[..., :, 16:18], 2.0), rtol=0.02)
    assert torch.allclose(out[..., :, 24:], torch.full_like(out[..., :, 24:], 2.5))


def test_zone_fit_on_a_crop_zone_map_matches_the_even_tiles_and_the_model_passes_it_on():
    torch.manual_seed(4)
    net = torch.rand(2, 2, 64, 64, dtype=torch.float64) + 1.0
    tof = paint(
        torch.rand(4, 8, 8, dtype=torch.float64) * 2 + 0.5,
        torch.ones(4, 8, 8, dtype=torch.bool),
        regular_zones(64, 64, 8),
    ).view(2, 2, 64, 64)
    zf = ZoneFit(kappa=100.0)
    even, mapped = zf(net, tof), zf(net, tof, regular_zones(64, 64, 8).expand(2, 64, 64))
    moved = float((even - net).abs().mean())
    assert float((even - mapped).abs().mean()) < 0.1 * moved  # bilinear vs the 9 px box over 8 px zones
    m = TinyDepth(replace(CONFIGS["tinydepth-s"], zone_fit=0.15)).eval()
    assert count_parameters(m) == count_parameters(build("tinydepth-s"))  # the layer has no parameters
    x = torch.rand(2, 8, 64, 64)
    x[:, 6:] = tof.float()
    with torch.no_grad():
        assert torch.allclose(m(x), m(x, regular_zones(64, 64, 8).expand(2, 64, 64)), atol=0.05)
    with pytest.raises(ValueError, match="kappa"):
        ZoneFit(kappa=0.0)
