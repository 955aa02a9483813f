"""Ajna: an EVPropNet-style residual encoder-decoder on two stacked RGB frames, four outputs (u, v, Υ_u, Υ_v).

Input: the two frames stacked (6 x H x W, sRGB in [0, 1], H and W multiples of 2^stages; :func:`predict_padded`
pads anything else). Encoder: a 3x3 stem at full resolution, then one stage per entry of ``widths[1:]``,
each a strided :class:`~tinydepth.blocks.Bottleneck` followed by ``blocks[i]`` basic residual blocks.
Decoder: one up-projection per stage (Laina's UpProj at the coarse levels, FastUpProj at the fine ones),
its output concatenated with the encoder feature of the same resolution and fused by a 1x1 conv-BN-ReLU
(EVPropNet's skip connections), then a 3x3 head at full resolution. Output channels 0-1 are the flow in
pixels of the input image (``flow_scale`` times the head, so that initial outputs of order one mean a few
pixels); channels 2-3 are the raw uncertainty Υ that the loss preset interprets (:mod:`ajna.uncertainty`).

Sizes (checked by tests/test_model.py; FLOPs at 320x240 by ``torch.utils.flop_counter``, 2 per MAC):

- ``ajna``:   2,722,012 parameters, 6.23 GFLOPs (thesis: 2.72 M, ≈ 6.3 GFLOPs, 10.4 MB).
- ``ajna-s``: 120,884 parameters, 0.70 GFLOPs (micro-controller class, the analogue of ``tinydepth-s``).

FastUpProj throughout by default (``slow_levels = 0``): the same operator as UpProj, without the
multiplications by the unpooling's zeros.

The blocks are shared with TinyDepth (``tinydepth.blocks``): plain conv/BN/ReLU/add graphs that FX int8
quantisation traces.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from tinydepth.blocks import BasicBlock, Bottleneck, UpProj, conv_bn

IN_CHANNELS = 6
OUT_CHANNELS = 4


@dataclass(frozen=True)
class ModelConfig:
    widths: tuple[int, ...]  # stem, then one width per encoder stage
    blocks: tuple[int, ...]  # residual blocks after each stage's bottleneck
    slow_levels: int = 0  # decoder levels (from the coarsest) using UpProj; the rest FastUpProj
    flow_scale: float = 4.0  # pixels per unit of the head's flow output

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def multiple(self) -> int:
        return 2 ** (len(self.widths) - 1)


CONFIGS: dict[str, ModelConfig] = {
    "ajna": ModelConfig(widths=(12, 24, 48, 96, 168), blocks=(2, 1, 2, 2)),
    "ajna-s": ModelConfig(widths=(6, 12, 16, 24, 32), blocks=(0, 1, 1, 1)),
}


class Ajna(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        w = config.widths
        self.stem = nn.Sequential(conv_bn(IN_CHANNELS, w[0]), conv_bn(w[0], w[0]))
        self.stages = nn.ModuleList(
            nn.Sequential(Bottleneck(w[i], w[i + 1]), *[BasicBlock(w[i + 1]) for _ in range(config.blocks[i])])
            for i in range(len(w) - 1)
        )
        levels = len(w) - 1
        self.ups = nn.ModuleList(
            UpProj(w[i + 1], w[i], fast=(levels - 1 - i) >= config.slow_levels) for i in range(levels)
        )
        self.fuse = nn.ModuleList(conv_bn(2 * w[i], w[i], 1) for i in range(levels))
        self.head = nn.Conv2d(w[0], OUT_CHANNELS, 3, 1, 1)
        nn.init.normal_(self.head.weight, std=1e-3)
        nn.init.zeros_(self.head.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = [self.stem(x)]
        for stage in self.stages:
            skips.append(stage(skips[-1]))
        y = skips[-1]
        for i in reversed(range(len(self.stages))):
            y = self.fuse[i](torch.cat([self.ups[i](y), skips[i]], 1))
        out = self.head(y)
        return torch.cat([out[:, :2] * self.config.flow_scale, out[:, 2:]], 1)


def predict_padded(model: nn.Module, x: torch.Tensor, multiple: int) -> torch.Tensor:
    """Run ``model`` on N x 6 x H x W of any size: replicate-pad to a multiple, crop the output back."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph or pw:
        x = F.pad(x, (0, pw, 0, ph), mode="replicate")
    return model(x)[..., :h, :w]


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def flops(model: nn.Module, width: int = 320, height: int = 240) -> int:
    """Floating-point operations of one forward pass (batch 1) by torch.utils.flop_counter (2 per MAC),
    counted on a copy on the meta device (shapes only, no arithmetic)."""
    import copy

    from torch.utils.flop_counter import FlopCounterMode

    meta = copy.deepcopy(model).to("meta").eval()
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        meta(torch.zeros(1, IN_CHANNELS, height, width, device="meta"))
    return counter.get_total_flops()
