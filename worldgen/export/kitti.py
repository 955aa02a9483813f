"""KITTI 2015 scene-flow layout: ``training/image_2/NNNNNN_10.png`` + ``_11.png``, ``flow_noc/`` and
``flow_occ/NNNNNN_10.png`` and, for stereo datasets, ``disp_occ_0/NNNNNN_10.png``; ``index.json`` maps
each NNNNNN to its (scene, camera, frame). WorldGen's flow is defined only where the point stays
visible (``flow_fw_valid``), so ``flow_occ`` holds the same valid pixels as ``flow_noc``.

Encodings as the KITTI devkit's readers define them: flow is a 16-bit 3-channel PNG with
R = u·64 + 2¹⁵, G = v·64 + 2¹⁵, B = 1 where the flow is valid (u, v within ±512 px); disparity is a
16-bit PNG of d·256, 0 = invalid. Rounding to the nearest step keeps flow within 1/128 px and
disparity within 1/512 px of the dataset's values.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..preview import rgb_to_display
from .common import open_reader, require_pinhole, samples, stage_png

FLOW_LIMIT = (65535 - 2**15) / 64.0  # largest |u|, |v| a 16-bit channel stores


def flow_png(flow: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint16 in RGB order: u, v, valid."""
    ok = valid & np.all(np.abs(flow) <= FLOW_LIMIT, axis=-1)
    enc = np.where(ok[..., None], np.rint(flow.astype(np.float64) * 64.0 + 2**15), 0).astype(np.uint16)
    return np.dstack([enc, ok.astype(np.uint16)])


def disparity_png(disparity: np.ndarray) -> np.ndarray:
    d = np.where(np.isfinite(disparity) & (disparity > 0), disparity.astype(np.float64), 0.0)
    return np.clip(np.rint(d * 256.0), 0, 65535).astype(np.uint16)


def export(root: Path, out: Path, cameras=None, progress: bool = False) -> int:
    reader = open_reader(root, "kitti", ["rgb", "flow_fw", "flow_fw_valid"], cameras, optional=("disparity",))
    require_pinhole(reader, "kitti")
    last = reader.meta["frames_per_scene"] - 1
    train = out / "training"
    index, previous = [], None
    for ref, s in samples(reader, progress, "kitti"):
        # pairs (f, f+1): frame f's flow and image become _10, frame f+1's image _11
        image = rgb_to_display(s["rgb"])  # 8-bit sRGB, as every exported image
        if previous is not None and previous[0].scene == ref.scene and previous[0].camera == ref.camera:
            k = len(index) - 1
            stage_png(train / "image_2" / f"{k:06d}_11.png", image)
        if ref.frame < last:
            k = len(index)
            index.append({"id": f"{k:06d}", "scene": ref.scene, "camera": ref.camera, "frame": ref.frame})
            stage_png(train / "image_2" / f"{k:06d}_10.png", image)
            encoded = flow_png(s["flow_fw"], s["flow_fw_valid"])
            for folder in ("flow_noc", "flow_occ"):
                stage_png(train / folder / f"{k:06d}_10.png", encoded)
            if "disparity" in s:
                stage_png(train / "disp_occ_0" / f"{k:06d}_10.png", disparity_png(s["disparity"]))
        previous = (ref, s)
    (out / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    return len(index)
