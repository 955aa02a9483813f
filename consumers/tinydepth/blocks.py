"""Building blocks of TinyDepth: ResNet bottleneck/basic blocks and Laina et al.'s up-projections.

UpProj and FastUpProj follow Laina et al., "Deeper Depth Prediction with Fully Convolutional
Residual Networks" (3DV 2016): a 2x "unpooling" (each value to the top-left of a 2x2 block of
zeros) followed by a 5x5 convolution is the same as four small convolutions (3x3, 3x2, 2x3, 2x2)
whose outputs are interleaved; the fast form skips the zeros and is what the small model uses.
All blocks are plain conv/BN/ReLU/add graphs so that FX static int8 quantisation can trace them.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def conv_bn(cin: int, cout: int, k: int = 3, stride: int = 1, relu: bool = True) -> nn.Sequential:
    layers = [nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout)]
    return nn.Sequential(*layers, nn.ReLU(inplace=True)) if relu else nn.Sequential(*layers)


class BasicBlock(nn.Module):
    """ResNet basic residual block: two 3x3 convolutions and an identity shortcut."""

    def __init__(self, ch: int):
        super().__init__()
        self.body = nn.Sequential(conv_bn(ch, ch), conv_bn(ch, ch, relu=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.body(x) + x)


class Bottleneck(nn.Module):
    """ResNet bottleneck (1x1 reduce, strided 3x3, 1x1 expand) with a projection shortcut: opens a stage."""

    def __init__(self, cin: int, cout: int, stride: int = 2, reduction: int = 4):
        super().__init__()
        mid = max(cout // reduction, 4)
        self.body = nn.Sequential(conv_bn(cin, mid, 1), conv_bn(mid, mid, 3, stride), conv_bn(mid, cout, 1, relu=False))
        self.shortcut = conv_bn(cin, cout, 1, stride, relu=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.body(x) + self.shortcut(x))


def unpool2x(x: torch.Tensor) -> torch.Tensor:
    """Laina's unpooling: x[i, j] goes to (2i, 2j) of a twice-as-large map of zeros."""
    zero = x * 0.0
    n, c, h, w = x.shape
    return F.pixel_shuffle(torch.stack([x, zero, zero, zero], dim=2).reshape(n, c * 4, h, w), 2)


class UpConv(nn.Module):
    """Unpooling followed by a 5x5 convolution (the reference form of an up-convolution)."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 5, 1, 2, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(unpool2x(x))


class FastUpConv(nn.Module):
    """The same operator as :class:`UpConv` without multiplying zeros: four convolutions, interleaved.

    Output pixel (2i+r, 2j+c) sees only the 5x5 kernel taps that land on non-zero unpooled values:
    rows r::2 and columns c::2 of the kernel (3 or 2 taps each way), applied around input (i, j).
    """

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.c00 = nn.Conv2d(cin, cout, (3, 3), bias=False)
        self.c01 = nn.Conv2d(cin, cout, (3, 2), bias=False)
        self.c10 = nn.Conv2d(cin, cout, (2, 3), bias=False)
        self.c11 = nn.Conv2d(cin, cout, (2, 2), bias=False)

    @torch.no_grad()
    def load_from_5x5(self, weight: torch.Tensor) -> None:
        """Take the taps of a 5x5 :class:`UpConv` kernel so that both compute the same map."""
        self.c00.weight.copy_(weight[:, :, 0::2, 0::2])
        self.c01.weight.copy_(weight[:, :, 0::2, 1::2])
        self.c10.weight.copy_(weight[:, :, 1::2, 0::2])
        self.c11.weight.copy_(weight[:, :, 1::2, 1::2])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        xp = F.pad(x, (1, 1, 1, 1))
        o00 = self.c00(xp)  # rows i-1..i+1, cols j-1..j+1
        o01 = self.c01(xp[:, :, :, 1:])  # rows i-1..i+1, cols j..j+1
        o10 = self.c10(xp[:, :, 1:, :])  # rows i..i+1,   cols j-1..j+1
        o11 = self.c11(xp[:, :, 1:, 1:])  # rows i..i+1,   cols j..j+1
        n, c, h, w = o00.shape
        return F.pixel_shuffle(torch.stack([o00, o01, o10, o11], dim=2).reshape(n, c * 4, h, w), 2)


class UpProj(nn.Module):
    """Laina's up-projection: up-conv, ReLU, 3x3 conv on one branch, up-conv on the other; summed, ReLU."""

    def __init__(self, cin: int, cout: int, fast: bool = False):
        super().__init__()
        up = FastUpConv if fast else UpConv
        self.up1, self.bn1 = up(cin, cout), nn.BatchNorm2d(cout)
        self.conv, self.bn2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False), nn.BatchNorm2d(cout)
        self.up2, self.bn3 = up(cin, cout), nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = self.bn2(self.conv(F.relu(self.bn1(self.up1(x)))))
        return F.relu(a + self.bn3(self.up2(x)))


def FastUpProj(cin: int, cout: int) -> UpProj:  # noqa: N802 (named as in the paper)
    return UpProj(cin, cout, fast=True)
