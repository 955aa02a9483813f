"""WebDataset tar shards (``worldgen-NNNNNN.tar``, one per WorldGen shard): one sample per
(scene, camera, frame) under the key ``<scene>-<camera>-<frame>`` with every image-like modality as an
exact ``<name>.npy`` (float32 / uint32 / bool as in the shards), ``rgb.png`` (8-bit sRGB) beside it, and
``meta.json`` (scene, frame, camera, K, camera_to_world). Members follow WebDataset's convention
(files of one sample adjacent, named ``key.ext``); tar headers carry fixed times and owners, so the
same dataset gives the same bytes. Any WebDataset reader streams them (``webdataset.WebDataset``).
"""

from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

import numpy as np

from ..data import ShardReader
from ..format import MODALITIES, load_dataset_json
from ..preview import rgb_to_display
from .common import PINHOLE_METADATA, png_bytes, samples


def _member(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size, info.mtime, info.mode, info.uname, info.gname = len(data), 0, 0o644, "worldgen", "worldgen"
    tar.addfile(info, io.BytesIO(data))


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


def export(root: Path, out: Path, cameras=None, progress: bool = False) -> int:
    image_like = [m["name"] for m in load_dataset_json(root)["modalities"] if MODALITIES[m["name"]].layout == "image"]
    reader = ShardReader(root, image_like, metadata=PINHOLE_METADATA, cameras=cameras)
    count, tars = 0, {}
    try:
        for ref, s in samples(reader, progress, "webdataset"):
            if ref.shard not in tars:
                tars[ref.shard] = tarfile.open(out / f"worldgen-{ref.shard}.tar", "w", format=tarfile.USTAR_FORMAT)
            tar = tars[ref.shard]
            key = f"{ref.scene:06d}-{ref.camera}-{ref.frame:04d}"
            meta = {
                "scene": ref.scene,
                "frame": ref.frame,
                "camera": ref.camera,
                "K": s["K"].tolist(),
                "camera_to_world": s["camera_to_world"].tolist(),
            }
            _member(tar, f"{key}.meta.json", json.dumps(meta, sort_keys=True).encode())
            for name in image_like:
                if name == "rgb":
                    _member(tar, f"{key}.rgb.png", png_bytes(rgb_to_display(s["rgb"])))
                arr = s[name].astype(np.dtype(MODALITIES[name].dtype))  # the loader widens ids; store as written
                _member(tar, f"{key}.{name}.npy", _npy(arr))
            count += 1
    finally:
        for tar in tars.values():
            tar.close()
    return count
