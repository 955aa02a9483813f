"""WorldGen frame pairs -> Ajna items, through the public loader only (``worldgen.data``).

A pair is frames f and f+1 of one camera (``WorldGenDataset(..., pairs=True)``). The label is frame f's
``flow_fw`` (pixels) with its validity mask ``flow_fw_valid``: training and the non-occluded metrics
use only valid pixels. Linear RGB is converted with the sRGB curve (what a camera hands over).

For evaluation (``full=True``) the item also carries the flow *everywhere* a surface is seen, by the
format's own reprojection rule (docs/FORMAT.md, "Flow is exact reprojection"): X' = P_{f+1} P_f⁻¹ X with
X rebuilt from ``depth`` and ``K`` and the pose P of the pixel's ``instance`` (world-fixed where the
instance is not an object: the ground), projected by camera f+1 -- pinhole cameras only. On valid
pixels this reproduces ``flow_fw`` (consumers/ajna/tests/test_ajna_data.py); on occluded and out-of-view
pixels it is the motion the network cannot see, which the occluded-pixel EPE is measured against.

Training target (``target``): ``"valid"`` trains on ``flow_fw`` where ``flow_fw_valid`` only, so the loss never sees an
occluded pixel and Υ has no reason to rise there. ``"full"`` trains on every pixel where the reprojected flow is
defined (``flow_fw`` where valid, the reprojection elsewhere: occluded and out-of-view surface points), as the thesis's
FlyingChairs/FlyingThings3D labels are: the network cannot see where an occluded point went, its error is large there,
and the learned Υ with it -- what dodging (2.3.3), the gap (2.3.5) and the pile (2.3.6) threshold.

Training augmentation (deterministic: ``numpy.random.default_rng([seed, epoch, index])``): a random crop
(flow unchanged), a horizontal flip (u negated), the same brightness/contrast jitter on both frames and
a little sensor noise per frame. With ``static`` > 0, that share of the items becomes a *static pair*: frame f
twice (each with its own sensor noise), flow zero and valid everywhere -- what a camera that holds still over
a static world sees. The task scenes' and piles' cameras always move, and a network that never saw zero flow
invents motion on a static camera (the fragmentation regression in README's Ajna section).
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from tinydepth.data import linear_to_srgb
from worldgen.data import DEFAULT_METADATA, OBJECT_METADATA, WorldGenDataset
from worldgen.format import load_dataset_json

RGB, FLOW, VALID, BOUNDARY, DEPTH, INSTANCE = "rgb", "flow_fw", "flow_fw_valid", "boundary", "depth", "instance"
TRAIN_MODALITIES = [RGB, FLOW, VALID]
FULL_MODALITIES = [RGB, FLOW, VALID, DEPTH, INSTANCE]  # + boundary when the dataset has it
TARGETS = ("valid", "full")  # the training label: flow_fw where valid, or the reprojected flow wherever defined


def pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates (u right, v down), each H x W float64."""
    return np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)


def reproject_flow(
    depth: np.ndarray,
    instance: np.ndarray,
    K0: np.ndarray,
    K1: np.ndarray,
    c2w0: np.ndarray,
    w2c1: np.ndarray,
    object_ids: np.ndarray,
    poses0: np.ndarray,
    poses1: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Flow (H x W x 2, pixels) of every pixel with a surface by the format's reprojection rule, and the
    mask of pixels where it is defined (finite depth, in front of camera f+1). Pinhole cameras."""
    h, w = depth.shape
    u, v = pixel_grid(h, w)
    z = np.where(np.isfinite(depth), depth, 0.0).astype(np.float64)
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K0).T
    x = np.concatenate([rays * z[..., None], np.ones((h, w, 1))], -1)  # camera f, homogeneous
    xw = x @ c2w0.T
    motion = np.broadcast_to(np.eye(4), (h, w, 4, 4)).copy()
    for oid, p0, p1 in zip(object_ids, poses0, poses1):
        sel = instance == oid
        if sel.any():
            motion[sel] = p1 @ np.linalg.inv(p0)
    xc1 = np.einsum("ij,hwj->hwi", w2c1, np.einsum("hwij,hwj->hwi", motion, xw))[..., :3]
    zc = xc1[..., 2]
    ok = np.isfinite(depth) & (depth > 0) & (zc > 1e-9)
    proj = xc1 @ K1.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = proj[..., :2] / np.where(ok, zc, 1.0)[..., None]
    flow = np.where(ok[..., None], uv - np.stack([u, v], -1), 0.0)
    return flow.astype(np.float32), ok


def full_flow(sample: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`reproject_flow` of a ``pairs=True`` loader sample read with the object metadata:
    (2 x H x W flow, H x W defined)."""
    f0, f1 = sample["frame0"], sample["frame1"]
    ids = f0["object_ids"].numpy().astype(np.int64)
    index1 = {int(i): k for k, i in enumerate(f1["object_ids"].numpy().astype(np.int64))}
    keep = [k for k, i in enumerate(ids) if int(i) in index1]
    poses1 = f1["object_poses"].numpy()[[index1[int(ids[k])] for k in keep]]
    flow, ok = reproject_flow(
        f0[DEPTH][0].numpy(),
        f0[INSTANCE][0].numpy(),
        f0["K"].numpy(),
        f1["K"].numpy(),
        f0["camera_to_world"].numpy(),
        f1["world_to_camera"].numpy(),
        ids[keep],
        f0["object_poses"].numpy()[keep],
        poses1,
    )
    return torch.from_numpy(flow).permute(2, 0, 1).contiguous(), torch.from_numpy(ok)


def static_flow(sample: dict) -> torch.Tensor:
    """The flow every surface pixel would have if nothing but the camera moved (2 x H x W): :func:`full_flow`
    minus this is zero on the static world and the independent motion of an object where it moves."""
    f0, f1 = sample["frame0"], sample["frame1"]
    none = np.zeros(0, np.int64)
    flow, _ = reproject_flow(
        f0[DEPTH][0].numpy(),
        f0[INSTANCE][0].numpy(),
        f0["K"].numpy(),
        f1["K"].numpy(),
        f0["camera_to_world"].numpy(),
        f1["world_to_camera"].numpy(),
        none,
        np.zeros((0, 4, 4)),
        np.zeros((0, 4, 4)),
    )
    return torch.from_numpy(flow).permute(2, 0, 1).contiguous()


def full_target(sample: dict, occluded_weight: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``"full"`` training label of a ``pairs=True`` sample read with depth, instance and the object metadata:
    (2 x H x W flow, H x W mask) -- ``flow_fw`` where ``flow_fw_valid`` (the stored ground truth), the reprojected
    flow on the other pixels where it is defined (:func:`full_flow`). With ``occluded_weight`` != 1 the mask is a
    float weight: 1 on valid pixels, ``occluded_weight`` on the others where the flow is defined (they are a few
    per cent of a frame; the weight changes how much of the gradient they get, not the per-pixel optimum)."""
    f0 = sample["frame0"]
    flow, valid = f0[FLOW].float(), f0[VALID][0]
    reproj, defined = full_flow(sample)
    label = torch.where(valid[None], flow, reproj)
    if occluded_weight == 1.0:
        return label, valid | defined
    return label, valid.float() + occluded_weight * (defined & ~valid).float()


def stack_frames(rgb0: torch.Tensor, rgb1: torch.Tensor) -> torch.Tensor:
    """The network input: two sRGB frames (3 x H x W each, [0, 1]) stacked, 6 x H x W."""
    return torch.cat([rgb0, rgb1], 0).float()


def augment(
    item: dict[str, torch.Tensor], crop: tuple[int, int] | None, rng: np.random.Generator, static: float = 0.0
) -> dict[str, torch.Tensor]:
    """Random crop (W, H), horizontal flip, shared colour jitter, per-frame noise, and with probability ``static``
    a static pair; see the module docstring. ``static`` = 0 draws exactly what it drew before it existed."""
    x, flow, valid = item["input"], item["flow"], item["valid"]
    h, w = valid.shape
    if static > 0 and rng.random() < static:
        x, flow, valid = torch.cat([x[:3], x[:3]], 0), torch.zeros_like(flow), torch.ones_like(valid)
    if crop is not None:
        cw, ch = crop
        if cw > w or ch > h:
            raise ValueError(f"crop: {cw}x{ch} is larger than the dataset's {w}x{h} images")
        j0, i0 = int(rng.integers(0, w - cw + 1)), int(rng.integers(0, h - ch + 1))
        x, flow, valid = (
            x[:, i0 : i0 + ch, j0 : j0 + cw],
            flow[:, i0 : i0 + ch, j0 : j0 + cw],
            valid[i0 : i0 + ch, j0 : j0 + cw],
        )
    if rng.random() < 0.5:
        x, flow, valid = x.flip(-1), flow.flip(-1) * torch.tensor([-1.0, 1.0])[:, None, None], valid.flip(-1)
    gain, contrast = rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2)
    x = x.view(2, 3, *x.shape[-2:])
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (mean + (x - mean) * contrast) * gain
    noise = torch.from_numpy(rng.normal(0.0, 0.01, size=tuple(x.shape)).astype(np.float32))
    x = (x + noise).clamp(0, 1).reshape(6, *x.shape[-2:])
    return {"input": x.contiguous(), "flow": flow.contiguous(), "valid": valid.contiguous()}


class AjnaPairs(Dataset):
    """Consecutive-frame pairs of a WorldGen dataset with forward flow as Ajna items.

    Items: ``input`` 6 x H x W, ``flow`` 2 x H x W, ``valid`` H x W; with ``full`` also ``flow_full``
    2 x H x W and ``full_valid`` H x W (the reprojected flow, see the module docstring) and ``boundary``
    H x W (all False when the dataset has no ``boundary``). With ``target="full"`` ``flow``/``valid`` are
    :func:`full_target`'s label instead of ``flow_fw``/``flow_fw_valid`` (training only: evaluation keeps
    ``"valid"``). With ``augment`` (training) the draws come from ``default_rng([seed, epoch, index])``; call
    :meth:`set_epoch` every epoch. ``static``: the share of augmented items turned into static pairs (:func:`augment`).
    """

    def __init__(
        self,
        root,
        augment: bool = False,
        crop: tuple[int, int] | None = None,
        seed: int = 0,
        full: bool = False,
        verify: bool = True,
        static: float = 0.0,
        target: str = "valid",
        occluded_weight: float = 1.0,
    ):
        self.root = str(root)
        if target not in TARGETS:
            raise ValueError(f"target: unknown {target!r} (choose from {list(TARGETS)})")
        if not occluded_weight > 0 or (occluded_weight != 1.0 and target != "full"):
            raise ValueError(f"occluded weight: {occluded_weight} needs target full and a value > 0")
        meta = load_dataset_json(self.root)
        names = {m["name"] for m in meta["modalities"]}
        reproject = full or target == "full"
        missing = [m for m in (FULL_MODALITIES if reproject else TRAIN_MODALITIES) if m not in names]
        if missing:
            why = " (target full reprojects depth with ids)" if target == "full" and not full else ""
            raise ValueError(
                f"{root}: Ajna needs the modalities {missing}{why} (set them in [outputs]); "
                f"this dataset has {sorted(names)}"
            )
        model = ((meta.get("spec") or {}).get("camera") or {}).get("model") or "pinhole"
        if reproject and model != "pinhole":
            raise ValueError(f"{root}: camera.model is {model!r}; the reprojected flow needs a pinhole camera")
        mods = (FULL_MODALITIES + ([BOUNDARY] if BOUNDARY in names and full else [])) if reproject else TRAIN_MODALITIES
        self.pairs = WorldGenDataset(
            root, mods, pairs=True, verify=verify, metadata=DEFAULT_METADATA + (OBJECT_METADATA if reproject else ())
        )
        if len(self.pairs) == 0:
            raise ValueError(f"{root}: no consecutive frame pairs (needs at least 2 frames per scene)")
        if not 0.0 <= static < 1.0:
            raise ValueError(f"static pairs: {static} is not a share in [0, 1)")
        self.augment, self.crop, self.seed, self.full, self.static = augment, crop, seed, full, static
        self.target, self.occluded_weight = target, occluded_weight
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        s = self.pairs[i]
        f0, f1 = s["frame0"], s["frame1"]
        item = {
            "input": stack_frames(linear_to_srgb(f0[RGB]), linear_to_srgb(f1[RGB])),
            "flow": f0[FLOW].float(),
            "valid": f0[VALID][0],
        }
        if self.target == "full":
            item["flow"], item["valid"] = full_target(s, self.occluded_weight)
        if self.augment:
            return augment(item, self.crop, np.random.default_rng([self.seed, self.epoch, i]), self.static)
        if self.full:
            item["flow_full"], item["full_valid"] = full_flow(s)
            item["boundary"] = f0[BOUNDARY][0] if BOUNDARY in f0 else torch.zeros_like(item["valid"])
        return item
