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

ZoneFit (``zone_fit`` = kappa > 0, train ``--zone-fit``; off in the shipped TinyDepth-S): a parameter-free last
layer that corrects each ToF zone's level so that the zone's reading statistic of the output agrees with the
reading, trusted by kappa² / (kappa² + disagreement²) (:class:`ZoneFit`).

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
    zone_fit: float = 0.0  # > 0: the ZoneFit output layer with this kappa (log-depth disagreement at which a
    # zone's reading is trusted half); 0: off, as in checkpoints saved before it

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


def regular_zone_map(height: int, width: int, cells: int, device=None) -> torch.Tensor:
    """(H, W) zone index row * cells + col of evenly tiled zones (pixel centres decide): the map of a ToF whose
    square field of view is the image's (a centre crop of the thesis's co-located 45° rig)."""
    rows = ((torch.arange(height, device=device) + 0.5) * cells / height).long().clamp(0, cells - 1)
    cols = ((torch.arange(width, device=device) + 0.5) * cells / width).long().clamp(0, cells - 1)
    return rows[:, None] * cells + cols[None, :]


class ZoneFit(nn.Module):
    """The sensor consistency as a layer: correct the depth per zone so that the zone's reading statistic
    agrees with the reading, by as much as the reading can be trusted. No parameters.

    What an L5 zone reports (worldgen.sensors.tof.measure) is the mean depth of its strongest return, each ray
    weighted by 1 / z²: the near surface of a zone that also sees a far one. The layer computes the same statistic
    of the network's depth D, in log depth, with each pixel weighted by D⁻² times its closeness to the reading
    (exp(-(log D - log v)² / 2 tau²), which picks the return the reading came from; the weights carry no
    gradient), and the disagreement delta = log v - S per zone. The zone's trust is
    alpha = kappa² / (kappa² + delta²): a reading the network agrees with up to a few per cent (an exact reading
    once trained) pins the zone's level almost fully; one it contradicts by far (a stale zone, a thesis-noised
    one, the wrong return) hardly moves it; a zone without a valid value (0 in the painted ToF) not at all. The
    correction alpha * delta is interpolated bilinearly between zone centres (on a crop's zones: painted and
    box-filtered one zone wide, the same tent), normalised by the interpolated validity (an invalid zone takes its
    valid neighbours' correction): D' = D * exp(correction), clamped to (0, max_depth]. Within a zone the network's
    structure (edges, slopes) is kept; only its level follows the sensor.

    ``zones`` (N x H x W, -1 outside the ToF's field of view) is the training crops' zone map; None: evenly tiled
    ``cells`` x ``cells`` zones (a centre crop: eval, predict, flybench, the TorchScript export)."""

    def __init__(self, kappa: float, max_depth: float = MAX_DEPTH, cells: int = TOF_CELLS, tau: float = 0.1):
        super().__init__()
        if not kappa > 0:
            raise ValueError(f"zone_fit: kappa must be > 0, got {kappa}")
        self.kappa, self.max_depth, self.cells, self.tau = float(kappa), max_depth, cells, tau

    def forward(self, depth: torch.Tensor, tof: torch.Tensor, zones: torch.Tensor | None = None) -> torch.Tensor:
        n, v, h, w = depth.shape
        z2 = self.cells * self.cells
        regular = zones is None
        if regular:
            zones = regular_zone_map(h, w, self.cells, depth.device)
        zid = torch.where(zones >= 0, zones, torch.full_like(zones, z2)).expand(n, h, w)  # z2: outside the fov
        b = n * v
        zid = zid[:, None].expand(n, v, h, w).reshape(b, h * w)
        idx = (zid + torch.arange(b, device=depth.device)[:, None] * (z2 + 1)).reshape(-1)

        def zone_sum(x: torch.Tensor) -> torch.Tensor:
            out = torch.zeros(b * (z2 + 1), dtype=x.dtype, device=x.device)
            return out.index_add(0, idx, x.reshape(-1)).view(b, z2 + 1)

        t = tof.reshape(b, h * w)
        have = (t > 0).to(depth.dtype)
        count = zone_sum(have)
        valid = (count > 0) & (torch.arange(z2 + 1, device=depth.device) < z2)
        log_v = torch.log((zone_sum(t * have) / count.clamp_min(1.0)).clamp_min(1e-3))
        u = torch.log(depth.reshape(b, h * w).clamp_min(1e-3))
        with torch.no_grad():
            logit = -0.5 * ((u - log_v.gather(1, zid)) / self.tau) ** 2 - 2.0 * u
            top = torch.full((b, z2 + 1), -torch.inf, dtype=u.dtype, device=u.device)
            top = top.scatter_reduce(1, zid, logit, reduce="amax")
            weight = torch.exp(logit - top.gather(1, zid))
        stat = zone_sum(weight * u) / zone_sum(weight).clamp_min(1e-12)
        delta = torch.where(valid, log_v - stat, torch.zeros_like(stat))
        alpha = valid.to(u.dtype) * self.kappa**2 / (self.kappa**2 + delta.detach() ** 2)
        known = valid.to(u.dtype)
        if regular:  # bilinear between zone centres (size-generic, so an exported model takes any input size)
            grid = torch.stack([alpha * delta, known], 1)[..., :z2].reshape(b, 2, self.cells, self.cells)
            up = F.interpolate(grid, size=(h, w), mode="bilinear", align_corners=False)
        else:  # a crop's zones: painted, then box-filtered one zone wide (box * box: the same tent), per item
            painted = torch.stack([(alpha * delta).gather(1, zid), known.gather(1, zid)], 1).view(b, 2, h, w)
            side = zone_sum(torch.ones_like(t))[:, :z2].amax(1).sqrt().view(n, v)[:, 0]  # zone side, px, per item
            up = torch.cat([_box(painted[i * v : (i + 1) * v], int(side[i].round()) | 1) for i in range(n)])
        correction = (up[:, 0] / up[:, 1].clamp_min(0.05)).view(n, v, h, w)  # fades out far from readings
        return (depth * torch.exp(correction)).clamp(1e-3, self.max_depth)


def _box(x: torch.Tensor, k: int) -> torch.Tensor:
    """k x k mean filter with edge replication (k odd)."""
    return F.avg_pool2d(F.pad(x, (k // 2,) * 4, mode="replicate"), k, 1) if k > 1 else x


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
        self.zonefit = ZoneFit(config.zone_fit, config.max_depth) if config.zone_fit > 0 else None

    def forward(self, x: torch.Tensor, zones: torch.Tensor | None = None) -> torch.Tensor:
        """x: N x 8 x H x W (H, W multiples of 2**(stages+1)) -> N x 2 x H x W depth in metres. ``zones``
        (N x H x W) only matters to a ZoneFit model: the ToF zone map of augmented crops (None: even tiles)."""
        return self.depths(x, zones)[0]

    def depths(self, x: torch.Tensor, zones: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(output, the network's own depth before ZoneFit): the same tensor without a ZoneFit layer."""
        skips = [self.stem(x)]
        for stage in self.stages:
            skips.append(stage(skips[-1]))
        y = skips.pop()
        for up in self.ups:
            y = up(y) + skips.pop()
        y = F.interpolate(self.head(y), scale_factor=2.0, mode="bilinear", align_corners=False)
        if self.config.tof_residual:
            depth = self.output(y, self.prior(x[:, 6:8]))
        else:
            depth = torch.sigmoid(y) * self.config.max_depth
        if self.zonefit is not None:
            return self.zonefit(depth, x[:, 6:8], zones), depth
        return depth, depth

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
