"""TinyDepth: an 8-channel (two RGB views + two upsampled L5 maps) encoder-decoder predicting two metric depth maps.

Encoder: a strided stem, then three or four stages, each a strided :class:`Bottleneck` followed by
:class:`BasicBlock` residual blocks (ResNet style). Decoder: one up-projection per stage (UpProj at
the coarse levels, FastUpProj at the fine ones, or FastUpProj throughout) whose output is added to the
encoder feature of the same resolution (skip connection), a 3x3 head, and a final bilinear 2x
up-sampling. Output: ``max_depth * sigmoid``, metres, never normalised; channel 0 is the depth of
view C1, channel 1 of view C2.

Sizes (parameter counts are checked by tests/test_tinydepth_model.py):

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
    widths: tuple[int, ...]        # stem, then one width per encoder stage
    blocks: tuple[int, ...]        # residual blocks after each stage's bottleneck
    slow_levels: int = 2           # decoder levels (from the coarsest) using UpProj; the rest FastUpProj
    max_depth: float = MAX_DEPTH

    def to_dict(self) -> dict:
        return asdict(self)


CONFIGS: dict[str, ModelConfig] = {
    "tinydepth": ModelConfig(widths=(32, 64, 128, 256, 332), blocks=(2, 2, 3, 2), slow_levels=2),
    # "a reduced number of encoder-decoder blocks": three stages, FastUpProj throughout.
    "tinydepth-s": ModelConfig(widths=(8, 16, 24, 40), blocks=(1, 1, 2), slow_levels=0),
}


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
            for i, n in enumerate(config.blocks))
        levels = len(config.blocks)
        self.ups = nn.ModuleList(UpProj(w[i + 1], w[i], fast=(levels - 1 - i) >= config.slow_levels)
                                 for i in reversed(range(levels)))
        self.head = nn.Conv2d(w[0], 2, 3, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: N x 8 x H x W (H, W multiples of 2**(stages+1)) -> N x 2 x H x W depth in metres."""
        skips = [self.stem(x)]
        for stage in self.stages:
            skips.append(stage(skips[-1]))
        y = skips.pop()
        for up in self.ups:
            y = up(y) + skips.pop()
        y = F.interpolate(self.head(y), scale_factor=2.0, mode="bilinear", align_corners=False)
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
