"""What every exporter shares: sample iteration through the loader, PNG encoding, pinhole checks."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..data import SampleRef, ShardReader
from ..format import MODALITIES, FormatError, load_dataset_json, png_bytes

PINHOLE_METADATA = ("scene", "frame", "K", "camera_to_world", "world_to_camera")


def open_reader(
    root: Path, fmt: str, modalities: list[str], cameras: list[str] | None, optional: tuple[str, ...] = ()
) -> ShardReader:
    """A reader of ``modalities`` (plus whichever of ``optional`` the dataset has); one line naming what is missing."""
    have = [m["name"] for m in load_dataset_json(root)["modalities"]]
    missing = [m for m in modalities if m not in have]
    if missing:
        raise FormatError(
            f"{root}: {fmt} export needs {', '.join(missing)} (the dataset has {', '.join(have)}); "
            f"add them to [outputs] and render again"
        )
    wanted = list(modalities) + [m for m in optional if m in have and m not in modalities]
    return ShardReader(root, wanted, metadata=PINHOLE_METADATA, cameras=cameras)


def require_pinhole(reader: ShardReader, fmt: str) -> None:
    """Sintel's .cam and KITTI's calibration are pinhole; every camera of a dataset shares ``camera.model``."""
    model = reader.meta["spec"]["camera"].get("model", "pinhole")
    if model != "pinhole":
        raise FormatError(f"{reader.root}: {fmt} export needs pinhole cameras (camera.model is {model!r})")


def samples(reader: ShardReader, progress: bool, what: str) -> Iterator[tuple[SampleRef, dict]]:
    """Every sample in (scene, camera, frame) order with its arrays as numpy (H, W[, C])."""
    refs = sorted((r for rs in reader.shards.values() for r in rs), key=lambda r: (r.scene, r.camera, r.frame))
    images = {m for m in reader.modalities if MODALITIES[m].layout == "image"}
    for ref in tqdm(refs, desc=what, unit="sample", disable=not progress):
        yield ref, {k: _hwc(v.numpy()) if k in images else v.numpy() for k, v in reader.read(ref).items()}


def _hwc(a: np.ndarray) -> np.ndarray:
    """The loader's channel-first image back to the format's (H, W[, C])."""
    return a[0] if a.shape[0] == 1 else a.transpose(1, 2, 0)


def sequence_name(ref: SampleRef) -> str:
    return f"{ref.scene:06d}-{ref.camera}"


def stage_png(path: Path, image: np.ndarray) -> None:
    """A PNG into the export's private folder, which is published whole (worldgen.export): a plain write, with no
    per-file fsync and rename as :func:`worldgen.format.write_png` does for a picture published on its own."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png_bytes(image))
