"""MPI-Sintel layout: ``training/{clean,final}/<seq>/frame_NNNN.png``, ``flow/*.flo``, ``depth/*.dpt``,
``camdata_left/*.cam``, ``occlusions/*.png``, ``invalid/*.png``.

Binary formats as Sintel's SDK (sintel_io.py) and the Middlebury .flo spec define them: a float32 tag
202021.25 ('PIEH'), int32 width and height, then float32 data row-major (.flo: u, v interleaved);
.cam: the tag, then K (3x3 float64) and the world-to-camera [R|t] (3x4 float64). Frames count from 1;
``frame_NNNN.flo`` is the flow from frame N to N+1, so a sequence of F frames has F-1 flow files.
Both passes hold the dataset's rgb as 8-bit sRGB (WorldGen's rgb already carries whatever lens or
sensor effects the spec asked for, so there is no separate "final" rendering).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..preview import rgb_to_display
from .common import open_reader, require_pinhole, samples, sequence_name, stage_png

TAG = np.float32(202021.25)
UNKNOWN_FLOW = np.float32(1e10)  # Middlebury: |u| or |v| > 1e9 means unknown


def flo_bytes(flow: np.ndarray) -> bytes:
    h, w = flow.shape[:2]
    return TAG.tobytes() + np.array([w, h], "<i4").tobytes() + np.ascontiguousarray(flow, "<f4").tobytes()


def dpt_bytes(depth: np.ndarray) -> bytes:
    h, w = depth.shape
    return TAG.tobytes() + np.array([w, h], "<i4").tobytes() + np.ascontiguousarray(depth, "<f4").tobytes()


def cam_bytes(K: np.ndarray, world_to_camera: np.ndarray) -> bytes:
    return (
        TAG.tobytes()
        + np.ascontiguousarray(K, "<f8").tobytes()
        + np.ascontiguousarray(world_to_camera[:3], "<f8").tobytes()
    )


def export(root: Path, out: Path, cameras=None, progress: bool = False) -> int:
    reader = open_reader(root, "sintel", ["rgb", "depth", "flow_fw", "flow_fw_valid"], cameras)
    require_pinhole(reader, "sintel")
    last = reader.meta["frames_per_scene"] - 1
    train = out / "training"
    count = 0
    for ref, s in samples(reader, progress, "sintel"):
        seq, name = sequence_name(ref), f"frame_{ref.frame + 1:04d}"
        image = rgb_to_display(s["rgb"])
        for p in ("clean", "final"):
            stage_png(train / p / seq / f"{name}.png", image)
        _write(train / "depth" / seq / f"{name}.dpt", dpt_bytes(s["depth"]))
        _write(train / "camdata_left" / seq / f"{name}.cam", cam_bytes(s["K"], s["world_to_camera"]))
        if ref.frame < last:
            valid = s["flow_fw_valid"]
            surface = np.isfinite(s["depth"])
            flow = np.where(surface[..., None], s["flow_fw"], UNKNOWN_FLOW).astype(np.float32)
            _write(train / "flow" / seq / f"{name}.flo", flo_bytes(flow))
            # Sintel: occlusions = pixels that are occluded (or leave the image) in the next frame; invalid = no flow
            stage_png(train / "occlusions" / seq / f"{name}.png", np.where(surface & ~valid, 255, 0).astype(np.uint8))
            stage_png(train / "invalid" / seq / f"{name}.png", np.where(surface, 0, 255).astype(np.uint8))
        count += 1
    return count


def _write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
