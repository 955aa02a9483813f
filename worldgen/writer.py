"""The shard writer: the only code that writes dataset files.

A shard is rendered into a private folder ``shards/.tmp-<id>-<token>``; its manifest (sha256
of every file) is written last, atomically, and only then is the folder renamed to
``shards/<id>``. A shard folder without a manifest therefore never appears, and a crash
leaves only a temp folder that the end of the run (or the next run) removes. On an object store
(``--out s3://...``, :mod:`worldgen.storage`) there are no renames: the shard is rendered into a
local temp folder, its files are uploaded to ``shards/<id>/`` and the manifest last, so a shard
prefix without a manifest is debris that readers and resume treat as absent.

The plan is lazy: a shard's scenes are computed from its index (:func:`scenes_of`), never from a
list of every scene. ``dataset.json`` and every manifest are sealed with the checksum of their
own content (:func:`worldgen.format.seal_json`); :func:`damaged_shards` and ``--repair`` find and
re-render shards whose files no longer match.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from . import __version__
from .format import (DATASET_FILE, FORMAT_VERSION, MANIFEST_FILE, SHARDS_DIR, FormatError, load_dataset_json,
                     load_manifest, sample_stem, seal_json, shard_name, verify_shard, write_frame, write_json)
from .generators import class_names, generate_scene
from .renderers import make_renderer
from .scene import Scene
from .sensors.pipeline import camera_entries, render_camera
from .spec import Spec
from .storage import RemotePath, location, scratch_folder, upload_folder
from .tasks import metadata as task_metadata
from .transforms import invert


def shard_count(spec: Spec) -> int:
    return -(-spec.dataset.scenes // spec.dataset.scenes_per_shard)


def scenes_of(spec: Spec, shard: int) -> list[int]:
    """Scene indices of one shard: ``k*S ... min((k+1)*S, scenes) - 1``."""
    k = spec.dataset.scenes_per_shard
    return list(range(shard * k, min((shard + 1) * k, spec.dataset.scenes)))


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
                   for i, scenes in ((i, scenes_of(spec, i)) for i in range(shard_count(spec)))],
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
        **task_metadata(scene.task),  # gap / forest / dodge scenes (docs/FORMAT.md "Task scenes")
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


def check_target(out: Path, meta: dict, repair: bool = False) -> None:
    """Refuse to write into a folder that holds a dataset of another spec (checked before anything is written).

    A damaged or edited dataset.json is refused too, unless ``repair`` (then :func:`prepare` rewrites it).
    """
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a folder; choose a new --out")
    path = out / DATASET_FILE
    if not path.exists():
        return
    try:
        old = load_dataset_json(out)["spec_sha256"]
    except FormatError as e:
        if not repair:
            raise FileExistsError(f"{e}; or choose a new --out") from None
        old = _claimed_spec(path) or meta["spec_sha256"]  # unreadable: the user vouches for the spec
    if old != meta["spec_sha256"]:
        raise FileExistsError(f"{out}: holds a dataset of another spec (sha256 {str(old)[:12]}, this spec "
                              f"{meta['spec_sha256'][:12]}); choose a new --out")


def _claimed_spec(path: Path) -> str | None:
    """The spec_sha256 a damaged dataset.json still states, if it can be read at all."""
    try:
        value = json.loads(path.read_bytes()).get("spec_sha256")
    except (OSError, ValueError, RecursionError, AttributeError):
        return None
    return value if isinstance(value, str) else None


def prepare(out: Path, meta: dict, repair: bool = False) -> None:
    """Create or reopen ``out``: write dataset.json on first use (or repair) and clear crashed runs' temp folders."""
    check_target(out, meta, repair)
    (out / SHARDS_DIR).mkdir(parents=True, exist_ok=True)
    clean_debris(out)
    sealed = seal_json(meta)
    if not (out / DATASET_FILE).exists() or (repair and _read_or_none(out) != sealed):
        write_json(out / DATASET_FILE, sealed)


def _read_or_none(out: Path) -> dict | None:
    try:
        return load_dataset_json(out)
    except FormatError:
        return None


def clean_debris(out: Path) -> None:
    """Remove ``shards/.tmp-*``: shards a crashed or killed worker left half-written (never a finished shard).

    On an object store the debris is every shard prefix without a manifest (files of an interrupted upload).
    """
    if isinstance(out, RemotePath):
        for prefix in (out / SHARDS_DIR).iterdir():
            if not (prefix / MANIFEST_FILE).exists():
                prefix.rmtree()
        return
    for debris in (out / SHARDS_DIR).glob(".tmp-*"):
        shutil.rmtree(debris, ignore_errors=True)


def pending_shards(out: Path, spec: Spec) -> list[int]:
    """Shards with no manifest yet: the work a (re)run still has to do."""
    return [i for i in range(shard_count(spec))
            if load_manifest(out / SHARDS_DIR / shard_name(i)) is None]


def damaged_shards(out: Path, spec: Spec) -> dict[int, list[str]]:
    """Finished shards whose manifest or files do not check out (every file is hashed), with their problems."""
    bad = {}
    for i in range(shard_count(spec)):
        folder = out / SHARDS_DIR / shard_name(i)
        if (folder / MANIFEST_FILE).exists():
            problems = verify_shard(folder)
            if not problems and load_manifest(folder).get("spec_sha256") != spec.sha256():
                problems = [f"{folder / MANIFEST_FILE}: rendered from another spec"]
            if problems:
                bad[i] = problems
    return bad


def discard_shard(out: Path, shard: int) -> None:
    """Take a damaged shard out of the dataset: renamed to a temp folder first, so a crash leaves only debris."""
    folder = out / SHARDS_DIR / shard_name(shard)
    if isinstance(folder, RemotePath):  # the manifest first: from then on the shard is absent, its files debris
        folder.fs.rm_file((folder / MANIFEST_FILE).path)
        folder.rmtree()
        return
    trash = out / SHARDS_DIR / f".tmp-{shard_name(shard)}-damaged-{uuid.uuid4().hex[:8]}"
    os.rename(folder, trash)
    shutil.rmtree(trash, ignore_errors=True)


def check_finite(meta: dict[str, np.ndarray], scene: int, camera: str, frame: int) -> None:
    """Poses and intrinsics must be finite: a spec whose magnitudes overflow fails here, before any shard exists."""
    for key in ("K", "camera_to_world", "world_to_camera", "object_poses", "timestamp"):
        if not np.all(np.isfinite(meta[key])):
            raise FloatingPointError(f"scene {scene} camera {camera} frame {frame}: {key} is not finite (a spec "
                                     f"value too large for float64 arithmetic?)")


def write_shard(spec: Spec, shard: int, out: str | Path) -> dict:
    """Render every scene of ``shard`` and publish the shard; a pure function of (spec, shard)."""
    scenes = scenes_of(spec, shard)
    modalities = set(spec.outputs.modalities())
    codec, half = spec.outputs.compression, spec.outputs.half_float
    renderer = make_renderer(spec)

    def fill(tmp: Path, seal: Callable[[list[str]], None]) -> list[dict]:
        samples = []
        for index in scenes:
            scene = generate_scene(spec, index)
            for c, cam in enumerate(scene.cameras):
                for frame, arrays in enumerate(render_camera(spec, scene, c, renderer, modalities)):
                    meta = frame_metadata(scene, c, frame)
                    check_finite(meta, index, cam.name, frame)
                    names = write_frame(tmp, sample_stem(index, cam.name, frame), arrays, meta, codec, half)
                    samples.append(sample_entry(meta, names))
                    seal(names)
        return samples

    return publish_shard(location(out), shard_name(shard), scenes, spec.sha256(), fill)


def publish_shard(out: Path, shard_id: str, scenes: list[int], spec_sha256: str,
                  fill: Callable[[Path, Callable[[list[str]], None]], list[dict]]) -> dict:
    """Publish ``shards/<shard_id>`` atomically: ``fill(tmp, seal)`` writes the files into a private folder and
    returns the samples; every file in it is checksummed into the sealed manifest, written last, and
    the folder is renamed into place. A finished shard is returned as it is (a rerun does nothing);
    an exception leaves nothing behind. The one way shards appear: the renderer and the closed loop use it.
    On an object store ``tmp`` is a local folder, uploaded file by file with the manifest last.

    ``seal(names)`` hands finished files to a thread that hashes and fsyncs them while ``fill`` goes on
    rendering (fsync mostly waits for the disk, and that wait is hidden behind rendering); files ``fill``
    never hands over (shard-level files) are sealed at the end.
    """
    final = out / SHARDS_DIR / shard_id
    existing = load_manifest(final)
    if existing is not None:
        return existing
    tmp = scratch_folder(final, uuid.uuid4().hex[:8])
    try:
        sealed = []
        with ThreadPoolExecutor(1, thread_name_prefix="worldgen-seal") as sealer:
            samples = fill(tmp, lambda names: sealed.append(sealer.submit(seal_files, tmp, names)))
            files = {name: entry for fut in sealed for name, entry in fut.result().items()}
        files.update(seal_files(tmp, sorted(p.name for p in tmp.iterdir() if p.name not in files)))
        manifest = seal_json({"format_version": FORMAT_VERSION, "shard": shard_id, "scenes": scenes,
                              "spec_sha256": spec_sha256, "samples": samples, "files": files})
        write_json(tmp / MANIFEST_FILE, manifest)
        if isinstance(final, RemotePath):
            upload_folder(tmp, final, MANIFEST_FILE)
        else:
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
