"""The shard writer: the only code that writes dataset files.

A shard is rendered into a private folder ``shards/.tmp-<id>-<token>``; its manifest (sha256
of every file) is written last, atomically, and only then is the folder renamed to
``shards/<id>``. A shard folder without a manifest therefore never appears, and a crash
leaves only a temp folder that the next run removes.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from . import __version__
from .format import (DATASET_FILE, FORMAT_VERSION, MANIFEST_FILE, SHARDS_DIR,
                     load_manifest, sample_stem, shard_name, write_frame, write_json)
from .generators import class_names, generate_scene
from .renderers import make_renderer
from .scene import Scene
from .sensors.pipeline import camera_entries, render_camera
from .spec import Spec
from .transforms import invert


def shard_scenes(spec: Spec) -> list[list[int]]:
    """Scene indices of each shard, in order."""
    n, k = spec.dataset.scenes, spec.dataset.scenes_per_shard
    return [list(range(s, min(s + k, n))) for s in range(0, n, k)]


def dataset_metadata(spec: Spec) -> dict:
    """The content of dataset.json: fully determined by the spec (no clocks, no host names)."""
    cameras = camera_entries(spec)  # the rig's cameras ([[sensors]]), or cam0
    union: dict[str, dict] = {}
    for cam in cameras:  # every modality once, described at the first camera that has it
        for m in cam["modalities"]:
            union.setdefault(m["name"], m)
    frames = spec.dataset.frames
    return {
        "format_version": FORMAT_VERSION,
        "worldgen_version": __version__,
        "name": spec.dataset.name,
        "spec": spec.model_dump(mode="json"),
        "spec_sha256": spec.sha256(),
        "fps": spec.dataset.fps,
        "frames_per_scene": frames,
        "cameras": cameras,
        "class_names": class_names(spec),
        "modalities": list(union.values()),
        "shards": [{"id": shard_name(i), "scenes": scenes, "samples": len(scenes) * frames * len(cameras)}
                   for i, scenes in enumerate(shard_scenes(spec))],
    }


def frame_metadata(scene: Scene, cam_index: int, frame: int) -> dict[str, np.ndarray]:
    cam = scene.cameras[cam_index]
    return {
        "scene": np.int64(scene.index),
        "frame": np.int64(frame),
        "timestamp": np.float64(scene.timestamp(frame)),
        "camera": np.str_(cam.name),
        "K": cam.intrinsics(frame),
        "camera_model": np.str_(cam.model),
        "camera_max_angle": np.float64(cam.max_angle),
        "camera_to_world": cam.poses[frame],
        "world_to_camera": invert(cam.poses[frame]),
        "resolution": np.array([cam.width, cam.height], dtype=np.int64),
        "object_ids": np.array([o.instance_id for o in scene.objects], dtype=np.uint32),
        "object_names": np.array([o.name for o in scene.objects], dtype=np.str_),
        "object_classes": np.array([o.semantic_class for o in scene.objects], dtype=np.uint32),
        "object_poses": np.array([o.poses[frame] for o in scene.objects], dtype=np.float64).reshape(-1, 4, 4),
        "object_parents": np.array([o.parent or "" for o in scene.objects], dtype=np.str_),
        "object_visible": np.array([o.visible_at(frame) for o in scene.objects], dtype=bool),
        "class_names": np.array(scene.class_names, dtype=np.str_),
    }


def sample_entry(meta: dict[str, np.ndarray], files: list[str]) -> dict:
    """A manifest ``samples`` entry: the sample's files plus its fixed-size metadata, so a loader need not
    open the NPZ for it (exact: JSON floats round-trip float64)."""
    return {"scene": int(meta["scene"]), "camera": str(meta["camera"]), "frame": int(meta["frame"]), "files": files,
            "metadata": {k: np.asarray(meta[k]).tolist() for k in ("timestamp", "K", "camera_to_world",
                                                                    "world_to_camera")}}


def seal_files(folder: Path, names: list[str]) -> dict[str, dict]:
    """fsync every file and return its manifest entry ``{sha256, bytes}`` (one read of each, from the page cache)."""
    files = {}
    for name in names:
        with open(folder / name, "rb") as f:
            h = hashlib.sha256()
            for block in iter(lambda: f.read(1 << 22), b""):
                h.update(block)
            os.fsync(f.fileno())
            files[name] = {"sha256": h.hexdigest(), "bytes": f.tell()}
    return files


def check_target(out: Path, meta: dict) -> None:
    """Refuse to write into a folder that holds a dataset of another spec (checked before anything is written)."""
    path = out / DATASET_FILE
    if not path.exists():
        return
    try:
        old = json.loads(path.read_text()).get("spec_sha256", "?")
    except (OSError, json.JSONDecodeError, AttributeError):
        raise FileExistsError(f"{path}: exists but is not a readable dataset.json; choose a new --out") from None
    if old != meta["spec_sha256"]:
        raise FileExistsError(f"{out}: holds a dataset of another spec (sha256 {str(old)[:12]}, this spec "
                              f"{meta['spec_sha256'][:12]}); choose a new --out")


def prepare(out: Path, meta: dict) -> None:
    """Create or reopen ``out``: write dataset.json on first use and clear a crashed run's temp folders."""
    check_target(out, meta)
    (out / SHARDS_DIR).mkdir(parents=True, exist_ok=True)
    for debris in (out / SHARDS_DIR).glob(".tmp-*"):
        shutil.rmtree(debris, ignore_errors=True)
    if not (out / DATASET_FILE).exists():
        write_json(out / DATASET_FILE, meta)


def pending_shards(out: Path, spec: Spec) -> list[int]:
    """Shards with no manifest yet: the work a (re)run still has to do."""
    return [i for i in range(len(shard_scenes(spec)))
            if load_manifest(out / SHARDS_DIR / shard_name(i)) is None]


def write_shard(spec: Spec, shard: int, out: str | Path) -> dict:
    """Render every scene of ``shard`` and publish the shard; a pure function of (spec, shard)."""
    out = Path(out)
    final = out / SHARDS_DIR / shard_name(shard)
    existing = load_manifest(final)
    if existing is not None:
        return existing
    scenes = shard_scenes(spec)[shard]
    modalities = set(spec.outputs.modalities())
    codec, half = spec.outputs.compression, spec.outputs.half_float
    renderer = make_renderer(spec)
    tmp = out / SHARDS_DIR / f".tmp-{shard_name(shard)}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir(parents=True)
    try:
        samples, sealed = [], []
        # Hashing and fsync of each sample run on a thread while the next frames render: fsync mostly waits
        # for the disk, and that wait is hidden behind rendering instead of paid at the end of the shard.
        with ThreadPoolExecutor(1, thread_name_prefix="worldgen-seal") as sealer:
            for index in scenes:
                scene = generate_scene(spec, index)
                for c, cam in enumerate(scene.cameras):
                    for frame, arrays in enumerate(render_camera(spec, scene, c, renderer, modalities)):
                        meta = frame_metadata(scene, c, frame)
                        names = write_frame(tmp, sample_stem(index, cam.name, frame), arrays, meta, codec, half)
                        samples.append(sample_entry(meta, names))
                        sealed.append(sealer.submit(seal_files, tmp, names))
            files = {name: entry for fut in sealed for name, entry in fut.result().items()}
        manifest = {"format_version": FORMAT_VERSION, "shard": shard_name(shard), "scenes": scenes,
                    "samples": samples, "files": files}
        write_json(tmp / MANIFEST_FILE, manifest)
        publish(tmp, final)
        return manifest
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def publish(tmp: Path, final: Path) -> None:
    """Rename a sealed shard folder (manifest written) to its final name, atomically."""
    if final.exists() and load_manifest(final) is None:
        shutil.rmtree(final)  # a folder without a manifest is not a shard (e.g. damaged by hand)
    try:
        os.rename(tmp, final)
    except OSError:
        if load_manifest(final) is None:  # not a concurrent duplicate that finished first
            raise
        shutil.rmtree(tmp, ignore_errors=True)
