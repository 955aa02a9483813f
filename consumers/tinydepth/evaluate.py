"""Metric depth evaluation (thesis eq. 5.6-5.8) of TinyDepth and of the ToF sensor alone.

Metrics are pooled over every valid pixel of the dataset (ground truth finite, in (0, max_depth]),
both views of every pair: RMSE = sqrt(mean (D - D*)^2) (eq. 5.6 with the square its name implies),
REL = mean |D - D*| / D*, delta_i = fraction with max(D / D*, D* / D) < 1.25^i.

The sensor baseline ("VL53L5CX (smooth)" in Table 5.1) uses the ToF reading alone: zones without a
valid value take the mean of their valid neighbours (repeated until every zone has one), the values
are painted over their pixels, pixels outside the ToF's field of view take the nearest zone's value,
and a box filter one zone wide smooths the result -- on evenly tiled zones that is exactly bilinear
interpolation between zone centres (box * box = tent).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from scipy import ndimage

from .augment import paint
from .model import TinyDepth

THRESHOLDS = (1.25, 1.25**2, 1.25**3)


@dataclass
class DepthMetrics:
    """Running sums; :meth:`summary` gives RMSE, REL and delta1..3 over all pixels added so far."""

    n: int = 0
    sq: float = 0.0
    rel: float = 0.0
    within: list[int] = field(default_factory=lambda: [0, 0, 0])

    def add(self, pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> None:
        p, g = pred[valid].double(), gt[valid].double()
        if p.numel() == 0:
            return
        p = p.clamp_min(1e-6)
        self.n += p.numel()
        self.sq += float(((p - g) ** 2).sum())
        self.rel += float(((p - g).abs() / g).sum())
        ratio = torch.maximum(p / g, g / p)
        for k, t in enumerate(THRESHOLDS):
            self.within[k] += int((ratio < t).sum())

    def summary(self) -> dict[str, float]:
        if self.n == 0:
            return {
                "rmse": math.nan,
                "rel": math.nan,
                "delta1": math.nan,
                "delta2": math.nan,
                "delta3": math.nan,
                "pixels": 0,
            }
        out = {"rmse": math.sqrt(self.sq / self.n), "rel": self.rel / self.n}
        out |= {f"delta{k + 1}": self.within[k] / self.n for k in range(3)}
        return out | {"pixels": self.n}


def fill_invalid_zones(values: torch.Tensor, valid: torch.Tensor, fallback: float) -> torch.Tensor:
    """Z x Z values with every invalid zone replaced by the mean of its valid 8-neighbours, grown outwards;
    ``fallback`` everywhere when no zone is valid."""
    v = torch.where(valid, values, torch.zeros_like(values)).double()[None, None]
    m = valid.double()[None, None]
    if not bool(valid.any()):
        return torch.full_like(values, fallback)
    kernel = torch.ones(1, 1, 3, 3, dtype=torch.float64)
    while bool((m == 0).any()):
        s = F.conv2d(v * m, kernel, padding=1)
        c = F.conv2d(m, kernel, padding=1)
        grow = (m == 0) & (c > 0)
        v = torch.where(grow, s / c.clamp_min(1), v)
        m = torch.where(grow, torch.ones_like(m), m)
    return v[0, 0].to(values.dtype)


def l5_baseline(l5: torch.Tensor, l5_valid: torch.Tensor, zones: torch.Tensor, max_depth: float = 4.0) -> torch.Tensor:
    """The smoothed, upsampled ToF reading as a dense depth map: V x Z x Z readings -> V x H x W metres."""
    out = []
    h, w = zones.shape
    z = l5.shape[-1]
    inside = (zones >= 0).numpy()
    if not inside.any():
        raise ValueError("no pixel lies in the ToF's field of view")
    # nearest in-footprint pixel for every pixel outside the field of view
    _, (ii, jj) = ndimage.distance_transform_edt(~inside, return_indices=True)
    nearest_zone = zones[torch.from_numpy(ii), torch.from_numpy(jj)]
    counts = torch.bincount(zones[zones >= 0], minlength=z * z)
    zone_px = float(counts[counts > 0].double().mean().sqrt())  # zone side in pixels
    k = max(1, int(round(zone_px)) | 1)  # odd, so the filter is centred
    for values, valid in zip(l5, l5_valid):
        filled = fill_invalid_zones(values, valid, max_depth / 2)
        img = paint(filled[None], torch.ones_like(valid)[None], nearest_zone)[0].double()
        smooth = F.avg_pool2d(F.pad(img[None, None], (k // 2,) * 4, mode="replicate"), k, 1)[0, 0]
        out.append(smooth.clamp(0, max_depth).to(l5.dtype))
    return torch.stack(out)


EDGE_RADIUS, EDGE_JUMP = 3, 0.05  # "at edges": within 3 px of an occlusion boundary (a 5 % relative depth step)


def edge_mask(
    depth: torch.Tensor, valid: torch.Tensor, radius: int = EDGE_RADIUS, jump: float = EDGE_JUMP
) -> torch.Tensor:
    """(..., H, W) bool: valid pixels within ``radius`` px (Chebyshev) of an occlusion boundary of the ground
    truth -- a 4-neighbour pair with relative depth step |dz| / min(z) > ``jump`` (WorldGen's ``boundary``
    rule without instance ids) or a valid pixel next to one without a surface in range."""
    shape = depth.shape
    d = depth.reshape(-1, 1, *shape[-2:]).double()
    v = valid.reshape(-1, 1, *shape[-2:])
    z = torch.where(v, d, torch.full_like(d, math.inf))
    step = torch.zeros_like(v)
    for dim in (2, 3):
        a, b = z.narrow(dim, 0, z.shape[dim] - 1), z.narrow(dim, 1, z.shape[dim] - 1)
        lo, hi = torch.minimum(a, b), torch.maximum(a, b)
        e = torch.where(torch.isinf(lo), torch.zeros_like(lo), (hi - lo) / lo.clamp_min(1e-9)) > jump
        after, before = ([0, 1, 0, 0], [1, 0, 0, 0]) if dim == 3 else ([0, 0, 0, 1], [0, 0, 1, 0])
        step = step | F.pad(e, after) | F.pad(e, before)  # both pixels of the pair
    near = F.max_pool2d(step.double(), 2 * radius + 1, 1, radius) > 0
    return (near & v).reshape(shape)


def read_mask(l5_valid: torch.Tensor, zones: torch.Tensor) -> torch.Tensor:
    """(N, V, H, W) bool: pixels whose zone has a valid reading in their own view (``l5_valid`` N x V x Z x Z,
    ``zones`` N x H x W); False outside the ToF's field of view. Its complement are the "silent" pixels,
    where only the network (or the baseline's neighbour filling) decides the depth."""
    n, v = l5_valid.shape[:2]
    idx = zones.clamp_min(0).reshape(n, 1, -1).expand(n, v, -1)
    hit = l5_valid.reshape(n, v, -1).gather(2, idx).reshape(n, v, *zones.shape[-2:])
    return hit & (zones >= 0)[:, None]


@torch.no_grad()
def evaluate(
    model: torch.nn.Module | None, loader, device: torch.device, max_depth: float = 4.0, baseline: bool = True
) -> dict[str, dict[str, float]]:
    """Metrics of ``model`` (when given) and of the ToF baseline over every batch of ``loader``.

    Batches come from :class:`tinydepth.data.TinyDepthPairs` with a ``zones`` entry per item. Besides the
    pooled metrics: at edges (``edge_*``, :func:`edge_mask`), in zones with a valid reading (``read_*``) and in
    zones without one (``silent_*``, :func:`read_mask`) -- where the error sits.
    """
    parts = ("all", "edge", "read", "silent")
    net, l5 = ({k: DepthMetrics() for k in parts} for _ in range(2))
    if model is not None:
        model.eval()
    for batch in loader:
        gt, valid = batch["depth"], batch["valid"]
        read = read_mask(batch["l5_valid"], batch["zones"])
        masks = {"all": valid, "edge": edge_mask(gt, valid), "read": valid & read, "silent": valid & ~read}
        if model is not None:
            x = batch["input"].to(device)
            # a TinyDepth module takes the zone map (its ZoneFit layer; exact on any crop); an exported
            # TorchScript model assumes evenly tiled zones, which the centre crops of the square rigs are
            zones = batch["zones"].to(device) if isinstance(model, TinyDepth) else None
            pred = (model(x) if zones is None else model(x, zones)).float().cpu()
            for k in parts:
                net[k].add(pred, gt, masks[k])
        if baseline:
            for i in range(gt.shape[0]):
                base = l5_baseline(batch["l5"][i], batch["l5_valid"][i], batch["zones"][i], max_depth)
                for k in parts:
                    l5[k].add(base, gt[i], masks[k][i])
    out = {}
    for name, m, on in (("tinydepth", net, model is not None), ("l5_smooth", l5, baseline)):
        if on:
            out[name] = m["all"].summary() | {k: v for p in parts[1:] for k, v in _part(m[p], p).items()}
    return out


def _part(m: DepthMetrics, prefix: str) -> dict[str, float]:
    """The metrics of one part of the pixels, keys prefixed (``edge_rmse``, ``silent_rel``, ...)."""
    return {f"{prefix}_{k}": v for k, v in m.summary().items() if k in ("rmse", "rel", "delta1", "pixels")}


def format_table(results: dict[str, dict[str, float]], reference: dict[str, dict[str, float]] | None = None) -> str:
    """A plain-text table, with the thesis's numbers alongside when ``reference`` is given."""
    lines = [
        f"{'method':<34}{'RMSE':>8}{'REL':>8}{'d1':>8}{'d2':>8}{'d3':>8}{'pixels':>11}{'edge d1':>9}"
        f"{'read REL':>10}{'silent REL':>12}{'silent px':>11}"
    ]
    for name, m in results.items():
        lines.append(
            f"{name:<34}{m['rmse']:>8.3f}{m['rel']:>8.3f}{m['delta1']:>8.3f}{m['delta2']:>8.3f}"
            f"{m['delta3']:>8.3f}{m['pixels']:>11d}{m.get('edge_delta1', math.nan):>9.3f}"
            f"{m.get('read_rel', math.nan):>10.3f}{m.get('silent_rel', math.nan):>12.3f}"
            f"{m.get('silent_pixels', 0):>11d}"
        )
    for name, m in (reference or {}).items():
        lines.append(
            f"{name:<34}{m['rmse']:>8.3f}{m['rel']:>8.3f}{m['delta1']:>8.3f}{m.get('delta2', math.nan):>8.3f}"
            f"{'':>8}{'':>11}"
        )
    return "\n".join(lines)


# Table 5.1 of the thesis (out-of-domain testing; trained on NYUv2).
THESIS_TABLE_5_1 = {
    "thesis: TinyDepth (l2)": {"rmse": 0.363, "rel": 0.056, "delta1": 0.928, "delta2": 0.983},
    "thesis: TinyDepth-S (l1, int8)": {"rmse": 0.632, "rel": 0.134, "delta1": 0.794, "delta2": 0.950},
    "thesis: VL53L5CX (smooth)": {"rmse": 0.896, "rel": 0.461, "delta1": 0.674, "delta2": 0.846},
}
