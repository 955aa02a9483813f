"""WorldGen view pairs -> TinyDepth's 8-channel input, through the public loader only (``worldgen.data``).

A training pair is two consecutive frames of one camera (``WorldGenDataset(..., pairs=True)``, which
also gives the relative pose ``T_1_0``), with the ``rgb``, ``depth`` and ToF (``tof_depth`` 8x8
metres, ``tof_status``, ``tof_zones``) modalities. The ToF image the network sees is painted here
from the 8x8 reading *after* the augmentation's per-zone noise, over the zone map given by the
dataset's ``tof_zones`` rectangles (pixel centre inside a zone's rectangle); where the dataset also
holds ``tof_image`` (the writer's own painting), the zone map is checked against it first. In the
thesis's setup (320 x 320 px at 45° with a 45° ToF) every zone is a 40 x 40 px patch.

Linear RGB is converted with the sRGB curve (what a real camera hands over) before augmentation.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from worldgen.data import WorldGenDataset
from worldgen.format import load_dataset_json

from .augment import AugmentConfig, Pair, augment, center_crop, paint, tof_noise

RGB, DEPTH, TOF_DEPTH, TOF_STATUS, TOF_ZONES, TOF_IMAGE = (
    "rgb",
    "depth",
    "tof_depth",
    "tof_status",
    "tof_zones",
    "tof_image",
)
TOF_EXACT, TOF_EXACT_STATUS = "tof_exact", "tof_exact_status"  # written by the realistic ToF model only
TOF_VALID_STATUS = 5  # ST UM2884 target_status "valid" (docs/FORMAT.md)
MODALITIES = [RGB, DEPTH, TOF_DEPTH, TOF_STATUS, TOF_ZONES, TOF_IMAGE]  # the last one optional
# The reading models a pair's ToF can come from: the simulator's exact reading, the realistic L5 model
# ([sensors.realistic]: the dataset's tof_depth, tof_exact being the exact one), and the thesis's augmentation
# (the exact reading plus Gaussian noise of a sigma from l5_sigmas, or no signal at all with p = l5_drop_p).
READINGS = ("exact", "realistic", "thesis")
MISMATCH_TOLERANCE = 0.005  # fraction of pixels on which rectangles and tof_image may disagree (edge ties)


def linear_to_srgb(x: torch.Tensor) -> torch.Tensor:
    x = x.clamp(0, 1)
    return torch.where(x <= 0.0031308, 12.92 * x, 1.055 * x.clamp_min(1e-12) ** (1 / 2.4) - 0.055)


def regular_zones(height: int, width: int, zones: int) -> torch.Tensor:
    """(H, W) zone index row * Z + col when Z x Z zones tile the image evenly (pixel centres decide)."""
    rows = torch.div((torch.arange(height) + 0.5) * zones, height, rounding_mode="floor").long().clamp(0, zones - 1)
    cols = torch.div((torch.arange(width) + 0.5) * zones, width, rounding_mode="floor").long().clamp(0, zones - 1)
    return rows[:, None] * zones + cols[None, :]


def zones_from_rectangles(rects: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(H, W) zone index of each pixel centre from the ``tof_zones`` rectangles (Z, Z, 4) [u0, v0, u1, v1];
    -1 outside every zone (NaN rectangles match nothing), the first zone on a shared edge."""
    r = rects.reshape(-1, 4).double()
    u = torch.arange(width, dtype=torch.float64) + 0.5
    v = torch.arange(height, dtype=torch.float64) + 0.5
    in_u = (u[None, :] >= r[:, 0:1]) & (u[None, :] < r[:, 2:3])  # Z² x W
    in_v = (v[None, :] >= r[:, 1:2]) & (v[None, :] < r[:, 3:4])  # Z² x H
    hit = in_v[:, :, None] & in_u[:, None, :]  # Z² x H x W
    first = hit.to(torch.uint8).argmax(0)
    return torch.where(hit.any(0), first, torch.full_like(first, -1))


def check_zones(
    zones: torch.Tensor, values: torch.Tensor, valid: torch.Tensor, image: torch.Tensor, where: str
) -> None:
    """The zone map must reproduce the dataset's own painted ToF image, or the ToF is not aligned as assumed."""
    painted = paint(values[None], valid[None], zones)[0]
    bad = (painted - image).abs() > 1e-4
    if float(bad.float().mean()) > MISMATCH_TOLERANCE:
        raise ValueError(
            f"{where}: tof_zones rectangles do not reproduce tof_image on {int(bad.sum())} pixels; "
            "TinyDepth needs a ToF whose zones are axis-aligned rectangles in the image "
            "(co-located, unrotated, pinhole camera)"
        )


def _reading(f0: dict, f1: dict, value: str, status: str) -> tuple[torch.Tensor, torch.Tensor]:
    l5 = torch.stack([f0[value].reshape(f0[value].shape[-2:]), f1[value].reshape(f1[value].shape[-2:])])
    valid = torch.stack([f0[status].reshape(l5.shape[-2:]), f1[status].reshape(l5.shape[-2:])]) == TOF_VALID_STATUS
    return l5, valid


def sample_to_pair(sample: dict, where: str = "sample", check: bool = True, reading: str = "stored") -> Pair:
    """One ``pairs=True`` sample of the loader -> an un-augmented :class:`Pair`.

    ``reading``: "stored" the dataset's ``tof_depth`` as it is; "exact" the exact reading (``tof_exact`` of a
    realistic-model dataset, else ``tof_depth``); "realistic" the realistic model's ``tof_depth`` (the dataset
    must have been rendered with ``[sensors.realistic]``).
    """
    f0, f1 = sample["frame0"], sample["frame1"]
    missing = [m for m in MODALITIES[:-1] if m not in f0]
    if missing:
        raise ValueError(f"{where}: TinyDepth needs the modalities {missing} (render with a [[sensors]] tof)")
    realistic = TOF_EXACT in f0
    if reading == "realistic" and not realistic:
        raise ValueError(f"{where}: the realistic ToF reading needs a dataset rendered with [sensors.realistic]")
    if reading == "exact" and realistic:
        l5, valid = _reading(f0, f1, TOF_EXACT, TOF_EXACT_STATUS)
    else:
        l5, valid = _reading(f0, f1, TOF_DEPTH, TOF_STATUS)
    h, w = f0[DEPTH].shape[-2:]
    zones = zones_from_rectangles(f0[TOF_ZONES], h, w)  # a rigid rig: the same for both frames
    if check and TOF_IMAGE in f0:
        for k, f in enumerate((f0, f1)):
            check_zones(zones, l5[k].float(), valid[k], f[TOF_IMAGE].reshape(h, w).float(), where)
    return Pair(
        rgb=linear_to_srgb(torch.stack([f0[RGB], f1[RGB]]).float()),
        depth=torch.stack([f0[DEPTH][0], f1[DEPTH][0]]).float(),
        l5=l5.float(),
        l5_valid=valid,
        zones=zones,
        K=f0["K"].double(),
        T_2_1=sample["T_1_0"].double(),
    )


def pair_to_item(p: Pair, max_depth: float = 4.0) -> dict[str, torch.Tensor]:
    """The tensors a training step needs: ``input`` 8 x S x S = (rgb C1, rgb C2, ToF image C1, ToF image C2)."""
    l5_image = paint(p.l5, p.l5_valid, p.zones)
    depth = p.depth
    valid = torch.isfinite(depth) & (depth > 0) & (depth <= max_depth)
    T = p.T_2_1
    return {
        "input": torch.cat([p.rgb[0], p.rgb[1], l5_image], 0).float(),
        "rgb": p.rgb.float(),
        "depth": torch.where(valid, depth, torch.zeros_like(depth)).float(),
        "valid": valid,
        "l5": p.l5.float(),
        "l5_valid": p.l5_valid,
        "zones": p.zones,
        "K": p.K.float(),
        "T_2_1": T.float(),
        "T_1_2": torch.linalg.inv(T).float(),
    }


class TinyDepthPairs(Dataset):
    """Pairs of a WorldGen dataset as TinyDepth items; augmented (training) or centre-cropped (evaluation).

    Augmentation draws come from ``numpy.random.default_rng([seed, epoch, index])``: the same
    (seed, epoch) gives the same batches whatever the worker count; call :meth:`set_epoch` each epoch.
    Without augmentation, ``noise_cfg`` adds only its ToF noise / dropout (:func:`tinydepth.augment.tof_noise`)
    to the centre crop, from ``default_rng([seed, index])``: a fixed, reproducible noisy sensor.

    ``reading`` picks the ToF every item sees ("stored", "exact", "realistic"; "thesis" = the exact
    reading with ``noise_cfg``'s noise). ``reading_mix`` (training) instead draws each item's reading model
    from :data:`READINGS` with these weights, from ``default_rng([seed, epoch, index, 1, stream])``; a
    "thesis" item gets the augmentation's ToF noise, the others none. ``stream`` separates the draws of the
    datasets of one mix.
    """

    def __init__(
        self,
        root,
        size: int = 320,
        augment_cfg: AugmentConfig | None = None,
        seed: int = 0,
        offset: int = 1,
        max_depth: float = 4.0,
        verify: bool = True,
        noise_cfg: AugmentConfig | None = None,
        reading: str = "stored",
        reading_mix: tuple[float, float, float] | None = None,
        stream: int = 0,
    ):
        self.root = root
        if reading not in ("stored",) + READINGS:
            raise ValueError(f"reading: {reading!r} is not one of {('stored',) + READINGS}")
        if reading_mix is not None and (
            len(reading_mix) != len(READINGS) or min(reading_mix) < 0 or sum(reading_mix) <= 0
        ):
            raise ValueError(
                f"reading mix: {len(READINGS)} non-negative weights for {'/'.join(READINGS)} "
                f"with a positive sum, got {list(reading_mix)}"
            )
        self.reading, self.reading_mix, self.stream = reading, reading_mix, stream
        self.pairs = WorldGenDataset(
            root,
            _modalities(root, reading != "stored" or reading_mix is not None),
            pairs=True,
            offset=offset,
            verify=verify,
        )
        if len(self.pairs) == 0:
            raise ValueError(f"{root}: no frame pairs {offset} apart (needs at least {offset + 1} frames per scene)")
        self.size, self.seed, self.max_depth = size, seed, max_depth
        self.augment_cfg = None if augment_cfg is None else replace(augment_cfg, size=size)
        self.noise_cfg = noise_cfg
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def reading_for(self, i: int) -> str:
        """The reading model item ``i`` gets this epoch: ``reading``, or a draw from ``reading_mix``."""
        if self.reading_mix is None:
            return self.reading
        w = np.asarray(self.reading_mix, dtype=np.float64)
        u = np.random.default_rng([self.seed, self.epoch, i, 1, self.stream]).random()
        return READINGS[min(int(np.searchsorted(np.cumsum(w / w.sum()), u, side="right")), len(READINGS) - 1)]

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        a, b = self.pairs.items[i]
        where = f"{self.root}: scene {a.scene} frames {a.frame},{b.frame}"
        cfg = self.augment_cfg
        reading = self.reading_for(i)
        if self.reading_mix is not None and cfg is not None and reading != "thesis":
            cfg = replace(cfg, l5_noise_p=0.0, l5_drop_p=0.0)  # same draws, no ToF noise or dropout
        stored = "exact" if reading == "thesis" else reading
        # the tof_image check holds for the dataset's own tof_depth only
        pair = sample_to_pair(self.pairs[i], where=where, check=stored in ("stored", "realistic"), reading=stored)
        if cfg is not None:
            key = [self.seed, self.epoch, i] + ([self.stream] if self.stream else [])
            pair = augment(pair, cfg, np.random.default_rng(key))
        else:
            pair = center_crop(pair, self.size)
            if self.noise_cfg is not None:
                pair = tof_noise(pair, self.noise_cfg, np.random.default_rng([self.seed, i]))
        return pair_to_item(pair, self.max_depth)


def _modalities(root, exact: bool) -> list[str]:
    """What to read from ``root``: the TinyDepth modalities, ``tof_image`` when present, and the exact reading
    of a realistic-model dataset when ``exact``."""
    meta = load_dataset_json(Path(root))
    names = {m["name"] for m in meta["modalities"]} | {
        m["name"] for c in meta["cameras"] for m in c.get("modalities", [])
    }
    missing = [m for m in MODALITIES[:-1] if m not in names]
    if missing:
        raise ValueError(
            f"{root}: TinyDepth needs the modalities {missing}; this dataset has {sorted(names)} "
            "(render a spec with a [[sensors]] tof, e.g. scenespecs/tinydepth_pile.toml)"
        )
    mods = MODALITIES if TOF_IMAGE in names else MODALITIES[:-1]
    return mods + ([TOF_EXACT, TOF_EXACT_STATUS] if exact and TOF_EXACT in names else [])
