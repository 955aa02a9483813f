"""TinyDepth: an 8-channel (two RGB views + two upsampled L5 maps) encoder-decoder predicting two metric depth maps.

Encoder: a strided stem, then three or four stages, each a strided :class:`Bottleneck` followed by
:class:`BasicBlock` residual blocks (ResNet style). Decoder: one up-projection per stage (UpProj at
the coarse levels, FastUpProj at the fine ones, or FastUpProj throughout) whose output is added to the
encoder feature of the same resolution (skip connection), a 3x3 head, and a final bilinear 2x
up-sampling. Output: ``max_depth * sigmoid``, metres, never normalised; channel 0 is the depth of
view C1, channel 1 of view C2.

Residual on the ToF (``tof_residual``, on for both sizes): the head's output is a correction added, in
logit space, to a ToF prior D0 computed from the input's own ToF channels (no parameters):
D = max_depth * sigmoid(logit(D0 / max_depth) + head), i.e. D / (max_depth - D) = e^head * D0 / (max_depth - D0),
close to D0 * e^head for depths well below max_depth -- a multiplicative, so roughly scale-free, correction.
D0 is the masked mean of each view's painted ToF image over an 8 x 8 grid of cells (pixels with value 0
carry no signal), empty cells filled from their neighbours, then the mean of the valid cells, then
max_depth / 2, bilinearly up-sampled to the image: on evenly tiled zones exactly the ``l5_smooth``
baseline of evaluate.py, so an untrained network starts at the sensor's accuracy and learns what the
sensor gets wrong (the thesis's "residual learning" applied to the output, not only inside the encoder).
Without a ToF signal the prior is flat and the network has to infer depth from the images alone.

Gate (``gate``, train ``--gate``; off in the shipped TinyDepth-S): two more head channels give a per-pixel
confidence c = sigmoid(g) and the correction becomes c * r. It starts at c = sigmoid(-2) everywhere, so the
untrained network stays near its prior, and opens only where the losses pay for moving: a correction that
is right where the reading is wrong and zero where the reading is right no longer have to come from one
map. It adds 2 * (widths[0] * 9 + 1) parameters (146 for tinydepth-s).

Sizes (parameter counts are checked by consumers/tinydepth/tests/test_tinydepth_model.py):

- ``tinydepth``:   15,764,083 parameters (thesis: 15.782 M, 61 MB float32).
- ``tinydepth-s``:  159,962 parameters (thesis: 0.156 M, 0.644 MB after int8 quantisation).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .blocks import BasicBlock, Bottleneck, UpProj, conv_bn

IN_CHANNELS = 8
MAX_DEPTH = 4.0


@dataclass(frozen=True)
class ModelConfig:
    widths: tuple[int, ...]  # stem, then one width per encoder stage
    blocks: tuple[int, ...]  # residual blocks after each stage's bottleneck
    slow_levels: int = 2  # decoder levels (from the coarsest) using UpProj; the rest FastUpProj
    max_depth: float = MAX_DEPTH
    tof_residual: bool = False  # predict a correction of the ToF prior (see the module docstring); False
    # is the plain max_depth * sigmoid output of checkpoints saved before it
    gate: bool = False  # with tof_residual: a per-pixel confidence c in (0, 1) scales the correction (c * r);
    # False: the head's correction alone, as in checkpoints saved before it

    def to_dict(self) -> dict:
        return asdict(self)


CONFIGS: dict[str, ModelConfig] = {
    "tinydepth": ModelConfig(widths=(32, 64, 128, 256, 332), blocks=(2, 2, 3, 2), slow_levels=2, tof_residual=True),
    # "a reduced number of encoder-decoder blocks": three stages, FastUpProj throughout.
    "tinydepth-s": ModelConfig(widths=(8, 16, 24, 40), blocks=(1, 1, 2), slow_levels=0, tof_residual=True),
}

TOF_CELLS = 8  # the L5's 8 x 8 zones
GATE_INIT = -2.0  # initial confidence logit of a gated head: c = sigmoid(-2) = 0.12


class ToFPrior(nn.Module):
    """The dense ToF prior D0 (N x 2 x H x W, metres) from the painted ToF channels (N x 2 x H x W).

    No parameters; kept a module so that quantisation can leave it in float (quantize.py)."""

    def __init__(self, max_depth: float = MAX_DEPTH, cells: int = TOF_CELLS):
        super().__init__()
        self.max_depth, self.cells = max_depth, cells

    def forward(self, tof: torch.Tensor) -> torch.Tensor:
        m = (tof > 0).to(tof.dtype)
        s = F.adaptive_avg_pool2d(tof * m, self.cells)
        c = F.adaptive_avg_pool2d(m, self.cells)
        v = s / c.clamp_min(1e-6)
        have = (c > 0).to(tof.dtype)
        # one ring of neighbours (3 x 3 masked mean), then the mean of the valid cells, then max_depth / 2
        ns = F.avg_pool2d(v * have, 3, 1, 1, count_include_pad=False)
        nc = F.avg_pool2d(have, 3, 1, 1, count_include_pad=False)
        v = torch.where(have > 0, v, torch.where(nc > 0, ns / nc.clamp_min(1e-6), torch.zeros_like(v)))
        have = torch.maximum(have, (nc > 0).to(tof.dtype))
        total = have.sum(dim=(2, 3), keepdim=True)
        mean = torch.where(
            total > 0,
            (v * have).sum(dim=(2, 3), keepdim=True) / total.clamp_min(1.0),
            torch.full_like(total, self.max_depth / 2),
        )
        v = torch.where(have > 0, v, mean)
        return F.interpolate(v, size=tof.shape[-2:], mode="bilinear", align_corners=False)


class ResidualOutput(nn.Module):
    """D = max_depth * sigmoid(logit(D0 / max_depth) + c * r): the head's r corrects the prior D0, scaled by the
    per-pixel confidence c = sigmoid(g) of a gated head (N x 4 x H x W: r1, r2, g1, g2; c = 1 without a gate).
    Float, kept out of quantisation with the head."""

    def __init__(self, max_depth: float = MAX_DEPTH, margin: float = 1e-3, gated: bool = False):
        super().__init__()
        self.max_depth, self.margin, self.gated = max_depth, margin, gated

    def forward(self, r: torch.Tensor, prior: torch.Tensor) -> torch.Tensor:
        if self.gated:
            r, g = r.chunk(2, dim=1)
            r = torch.sigmoid(g) * r
        p = (prior / self.max_depth).clamp(self.margin, 1.0 - self.margin)
        return torch.sigmoid(torch.log(p) - torch.log1p(-p) + r) * self.max_depth


class TinyDepth(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        if len(config.widths) != len(config.blocks) + 1:
            raise ValueError(f"widths {config.widths} needs exactly one more entry than blocks {config.blocks}")
        self.config = config
        w = config.widths
        self.stem = conv_bn(IN_CHANNELS, w[0], 3, 2)
        self.stages = nn.ModuleList(
            nn.Sequential(Bottleneck(w[i], w[i + 1], 2), *[BasicBlock(w[i + 1]) for _ in range(n)])
            for i, n in enumerate(config.blocks)
        )
        levels = len(config.blocks)
        self.ups = nn.ModuleList(
            UpProj(w[i + 1], w[i], fast=(levels - 1 - i) >= config.slow_levels) for i in reversed(range(levels))
        )
        gated = config.tof_residual and config.gate
        self.head = nn.Conv2d(w[0], 4 if gated else 2, 3, 1, 1)
        if config.tof_residual:
            self.prior, self.output = ToFPrior(config.max_depth), ResidualOutput(config.max_depth, gated=gated)
            if gated:  # the confidence starts uniform at sigmoid(GATE_INIT): close to the prior, trusting it
                with torch.no_grad():
                    self.head.weight[2:].zero_()
                    self.head.bias[2:].fill_(GATE_INIT)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: N x 8 x H x W (H, W multiples of 2**(stages+1)) -> N x 2 x H x W depth in metres."""
        skips = [self.stem(x)]
        for stage in self.stages:
            skips.append(stage(skips[-1]))
        y = skips.pop()
        for up in self.ups:
            y = up(y) + skips.pop()
        y = F.interpolate(self.head(y), scale_factor=2.0, mode="bilinear", align_corners=False)
        if self.config.tof_residual:
            return self.output(y, self.prior(x[:, 6:8]))
        return torch.sigmoid(y) * self.config.max_depth

    @property
    def multiple(self) -> int:
        return 2 ** (len(self.config.blocks) + 1)


def build(name: str) -> TinyDepth:
    if name not in CONFIGS:
        raise ValueError(f"unknown model {name!r} (choose from {sorted(CONFIGS)})")
    return TinyDepth(CONFIGS[name])


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def swap_views(x: torch.Tensor) -> torch.Tensor:
    """The 8-channel input with C1 and C2 exchanged: (rgb2, rgb1, l5_2, l5_1)."""
    return torch.cat([x[:, 3:6], x[:, 0:3], x[:, 7:8], x[:, 6:7]], dim=1)
