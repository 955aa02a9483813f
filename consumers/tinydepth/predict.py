"""Depth for one pair of images and their two 8x8 ToF readings, from files.

Images: any format OpenCV reads (sRGB, 8 or 16 bit), both the same size. Readings: Z x Z metres as
``.npy`` or text (``.txt``/``.csv``: Z rows of Z numbers, comma or whitespace separated); a zone
that is not finite or not > 0 is "no signal". The reading's grid is taken to cover the largest
centred square of the image (a ToF aligned with the camera, as in the thesis's 45° setup); that
square is what the network sees and what is written. Output: ``OUT.exr`` (float32 channels
``C1.Z`` and ``C2.Z``, metres) and ``OUT.png`` (both maps side by side, turbo colour map on a fixed
0-4 m scale, so a colour always means the same distance).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from worldgen.format import write_exr

from .augment import Pair, center_crop, paint
from .data import regular_zones

# TinyDepth-S's shipped weights, trained by consumers/tinydepth/recipe.sh (README "TinyDepth"): the float
# checkpoint (what predict/eval load without --checkpoint) and its int8 TorchScript export (--torchscript)
DEFAULT_CHECKPOINT = Path(__file__).parent / "weights" / "tinydepth-s.pt"
DEFAULT_INT8 = Path(__file__).parent / "weights" / "tinydepth-s-int8.pt"


def default_checkpoint() -> Path:
    if not DEFAULT_CHECKPOINT.is_file():
        raise FileNotFoundError(
            f"{DEFAULT_CHECKPOINT}: the shipped default weights are missing; give --checkpoint "
            "(model.pt from tinydepth train) or rerun consumers/tinydepth/recipe.sh"
        )
    return DEFAULT_CHECKPOINT


def load_image(path: str | Path) -> torch.Tensor:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
    if img is None:
        raise ValueError(f"{path}: not an image OpenCV can read")
    scale = 65535.0 if img.dtype == np.uint16 else 255.0 if img.dtype == np.uint8 else 1.0
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3][..., ::-1].astype(np.float32) / scale  # BGR(A) -> RGB
    return torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).clamp(0, 1)


def load_reading(path: str | Path) -> tuple[torch.Tensor, torch.Tensor]:
    """(values, valid), each Z x Z; values 0 where not valid."""
    path = Path(path)
    try:
        arr = (
            np.load(path)
            if path.suffix == ".npy"
            else np.loadtxt(path, delimiter="," if path.suffix == ".csv" else None, ndmin=2)
        )
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: unreadable ToF reading ({e})") from None
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] not in (4, 8):
        raise ValueError(f"{path}: a ToF reading is 8x8 (or 4x4) metres, got shape {arr.shape}")
    valid = np.isfinite(arr) & (arr > 0)
    return torch.from_numpy(np.where(valid, arr, 0.0)).float(), torch.from_numpy(valid)


def prepare_input(img1: torch.Tensor, img2: torch.Tensor, reading1, reading2, size: int) -> torch.Tensor:
    """The 1 x 8 x size x size network input for one pair."""
    if img1.shape != img2.shape:
        raise ValueError(f"the two images differ in size: {tuple(img1.shape[1:])} and {tuple(img2.shape[1:])}")
    (v1, ok1), (v2, ok2) = reading1, reading2
    if v1.shape != v2.shape:
        raise ValueError(f"the two ToF readings differ in shape: {tuple(v1.shape)} and {tuple(v2.shape)}")
    _, h, w = img1.shape
    side = min(h, w)
    y0, x0 = (h - side) // 2, (w - side) // 2
    zones = torch.full((h, w), -1, dtype=torch.long)
    zones[y0 : y0 + side, x0 : x0 + side] = regular_zones(side, side, v1.shape[-1])
    K = torch.eye(3, dtype=torch.float64)  # unused by the network; kept exact by the crop anyway
    p = Pair(
        rgb=torch.stack([img1, img2]),
        depth=torch.zeros(2, h, w),
        l5=torch.stack([v1, v2]),
        l5_valid=torch.stack([ok1, ok2]),
        zones=zones,
        K=K,
        T_2_1=torch.eye(4, dtype=torch.float64),
    )
    p = center_crop(p, size)
    return torch.cat([p.rgb[0], p.rgb[1], paint(p.l5, p.l5_valid, p.zones)], 0)[None].float()


def depth_to_color(depth: np.ndarray, max_depth: float = 4.0) -> np.ndarray:
    """BGR uint8: turbo colour map, near = red, far = blue, on the fixed [0, max_depth] metre scale."""
    norm = np.clip(1.0 - depth / max_depth, 0.0, 1.0)
    return cv2.applyColorMap((norm * 255 + 0.5).astype(np.uint8), cv2.COLORMAP_TURBO)


def write_outputs(depth: np.ndarray, out: str | Path, max_depth: float = 4.0) -> tuple[Path, Path]:
    """``depth`` 2 x H x W metres -> OUT.exr and OUT.png (each written via a temp file, then renamed)."""
    out = Path(out)
    exr, png = out.with_name(out.name + ".exr"), out.with_name(out.name + ".png")
    tmp_exr, tmp_png = exr.with_name(".tmp-" + exr.name), png.with_name(".tmp-" + png.name)
    write_exr(
        tmp_exr,
        {"C1.Z": np.ascontiguousarray(depth[0], np.float32), "C2.Z": np.ascontiguousarray(depth[1], np.float32)},
    )
    sheet = np.concatenate([depth_to_color(depth[0], max_depth), depth_to_color(depth[1], max_depth)], axis=1)
    if not cv2.imwrite(str(tmp_png), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 6]):
        tmp_exr.unlink(missing_ok=True)
        raise ValueError(f"{png}: cannot write")
    tmp_exr.replace(exr)
    tmp_png.replace(png)
    return exr, png


@torch.no_grad()
def predict_files(model, image1, image2, tof1, tof2, out, size: int = 320) -> tuple[Path, Path]:
    """Run ``model`` (a TinyDepth module or an exported TorchScript file's module) on one pair of files."""
    multiple = getattr(model, "multiple", 1)
    if size % multiple:
        raise ValueError(f"--size {size} is not a multiple of {multiple} (needed by this model)")
    x = prepare_input(load_image(image1), load_image(image2), load_reading(tof1), load_reading(tof2), size)
    depth = model.eval()(x)[0].float().numpy()
    return write_outputs(depth, out)
