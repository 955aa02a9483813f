"""PyTorch access to WorldGen shards: random access and shard-shuffled streaming.

Both datasets read only the shard format (docs/FORMAT.md), v2 or v1. Each file is hashed against
its shard manifest the first time a process reads it (the bytes are in memory anyway, so the
check costs one sha256 per file per process); a corrupt or missing file raises
:class:`~worldgen.format.FormatError` naming it. A v2 sample is read file by file: only the EXRs
of the requested modalities, the NPZ only when a mask, sensor array or object metadata is asked
for (the fixed-size metadata is in the manifest), and uncompressed EXRs are used in place
(worldgen.exr) straight from the memory-mapped file, so each image costs one copy, into its tensor.

Samples are dicts of tensors: images channel-first (``rgb`` 3xHxW float32, ``depth`` 1xHxW,
``normals`` 3xHxW, ``flow_fw``/``flow_bw`` 2xHxW, ids 1xHxW int64, masks 1xHxW bool) plus the
per-frame metadata (``K``, ``camera_to_world``, ``world_to_camera``, ``scene``, ``frame``,
``timestamp``; the variable-length ``object_ids``/``object_classes``/``object_poses`` and the task
scenes' numeric keys :data:`TASK_METADATA` (``goal``, ``throw_ids``, ...) when asked for with ``metadata=``,
which then needs a custom collate). With ``pairs=True`` a sample is ``{"frame0": ..., "frame1": ..., "T_1_0": ...}``,
two frames ``offset`` apart of one scene and camera, where ``T_1_0`` maps points from the first
frame's camera coordinates into the second's. With ``pairs="cameras"`` the two samples are two cameras of one
rig at the same frame (``camera_pairs``, by default the dataset's stereo pairs), with the same keys.

Multi-camera datasets (``[[sensors]]``): ``cameras=`` selects cameras by name; by default every camera that
holds all the requested modalities (so ``["rgb", "tof_image"]`` reads only cameras with a ToF). Sensor
arrays (``tof_depth`` ZxZ, ``tof_status``, ``tof_histogram`` ZxZxB, ``tof_zones`` ZxZx4) come as stored;
the variable-length ``events_*`` arrays too (batching them needs a custom collate), image-like ones
(``disparity``, ``tof_image``, ``event_frame``, ``event_voxel``) channel-first like the others.
"""

from __future__ import annotations

import hashlib
import io
import mmap
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from .exr import read_channels
from .format import (MODALITIES, SHARDS_DIR, FormatError, decode_exr, exr_name, load_dataset_json, load_manifest,
                     read_exr, sample_stem)

# Fixed-size metadata, batched by the default collate; per-object arrays (variable length) on request.
DEFAULT_METADATA = ("scene", "frame", "timestamp", "K", "camera_to_world", "world_to_camera")
OBJECT_METADATA = ("object_ids", "object_classes", "object_poses")
# The numeric per-scene keys of the task generators (docs/FORMAT.md "Task scenes"), on request; a frame
# without a requested key (another generator's dataset) raises FormatError naming the file and the key.
TASK_METADATA = ("start", "goal", "robot_radius", "gap_polygons", "gap_polygon_offsets", "gap_circle_centres",
                 "gap_circle_radii", "gap_clearance", "gap_wall_plane", "obstacle_ids", "obstacle_positions",
                 "obstacle_radii", "obstacle_heights", "obstacle_extents", "obstacle_yaws", "corridor", "throw_ids",
                 "throw_launch_times", "throw_launch_positions", "throw_launch_velocities", "throw_gravity",
                 "throw_closest_times", "throw_closest_points", "throw_closest_distances", "throw_hit",
                 "body_radius", "hover_position")


@dataclass(frozen=True)
class SampleRef:
    shard: str
    scene: int
    camera: str
    frame: int
    files: tuple[str, ...]


class ShardReader:
    """Reads samples of one dataset folder, verifying each file once per process."""

    def __init__(self, root: str | Path, modalities: list[str] | tuple[str, ...] | None = None, verify: bool = True,
                 metadata: tuple[str, ...] = DEFAULT_METADATA, cameras: list[str] | tuple[str, ...] | None = None):
        self.root = Path(root)
        bad = sorted(set(metadata) - set(DEFAULT_METADATA) - set(OBJECT_METADATA) - set(TASK_METADATA))
        if bad:
            raise ValueError(f"unknown metadata keys {bad}")
        self.metadata = tuple(metadata)
        self.meta = load_dataset_json(self.root)
        available = [m["name"] for m in self.meta["modalities"]]
        self.modalities = list(available if modalities is None else modalities)
        unknown = [m for m in self.modalities if m not in available]
        if unknown:
            raise ValueError(f"{self.root}: modalities {unknown} not in this dataset (it has {available})")
        self.cameras = _select_cameras(self.root, self.meta, self.modalities, cameras)
        self.verify = verify
        self.shards: dict[str, list[SampleRef]] = {}
        self._files: dict[str, dict] = {}
        self._versions: dict[str, int] = {}
        self._dirs = {entry["id"]: str(self.root / SHARDS_DIR / entry["id"]) for entry in self.meta["shards"]}
        self._frame_meta: dict[tuple, dict] = {}  # (shard, scene, camera, frame) -> manifest metadata (v2)
        for entry in self.meta["shards"]:
            manifest = load_manifest(self.root / SHARDS_DIR / entry["id"])
            if manifest is None:
                continue  # unfinished: does not exist for readers
            self._files[entry["id"]] = manifest["files"]
            self._versions[entry["id"]] = manifest.get("format_version", 1)
            for s in manifest["samples"]:
                if "metadata" in s:
                    self._frame_meta[(entry["id"], s["scene"], s["camera"], s["frame"])] = s["metadata"]
            self.shards[entry["id"]] = [SampleRef(entry["id"], s["scene"], s["camera"], s["frame"], tuple(s["files"]))
                                        for s in manifest["samples"] if s["camera"] in self.cameras]
        if not self.shards:
            raise FormatError(f"{self.root}: no finished shards")
        self._verified: set[str] = set()

    def _read(self, shard: str, name: str) -> np.ndarray:
        """The file's bytes, memory-mapped (read-only uint8), checked against the manifest once per process.

        The size is compared with the manifest before mapping, so a truncated file is an error, not a crash.
        """
        path = os.path.join(self._dirs[shard], name)
        entry = self._files[shard].get(name)
        try:
            with open(path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                if entry is None or size != entry["bytes"] or size == 0:
                    raise FormatError(f"{path}: checksum mismatch, the shard is corrupt (worldgen inspect --verify)")
                data = np.frombuffer(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ), np.uint8)
        except FileNotFoundError:
            raise FormatError(f"{path}: missing (listed in the shard manifest)") from None
        except OSError as e:
            raise FormatError(f"{path}: unreadable: {e.strerror or e}") from None
        key = f"{shard}/{name}"
        if self.verify and key not in self._verified:
            if hashlib.sha256(data.data).hexdigest() != entry["sha256"]:
                raise FormatError(f"{path}: checksum mismatch, the shard is corrupt (worldgen inspect --verify)")
            self._verified.add(key)
        return data

    def read(self, ref: SampleRef) -> dict[str, torch.Tensor]:
        stem = sample_stem(ref.scene, ref.camera, ref.frame)
        version = self._versions[ref.shard]
        frame_meta = self._frame_meta.get((ref.shard, ref.scene, ref.camera, ref.frame))
        npz_keys = [m for m in self.modalities if MODALITIES[m].file == "npz"]
        npz_keys += [k for k in self.metadata if frame_meta is None or k in OBJECT_METADATA or k in TASK_METADATA]
        out: dict[str, torch.Tensor] = {}
        if npz_keys:
            path = os.path.join(self._dirs[ref.shard], f"{stem}.npz")
            npz = _decoding(path, _npz_arrays, self._read(ref.shard, f"{stem}.npz"), npz_keys)
            lacking = [k for k in self.metadata if k in npz_keys and k not in npz]
            if lacking:
                raise FormatError(f"{path}: no metadata {lacking} (not a task dataset of that kind?)")
            lacking = [k for k in npz_keys if k not in npz]
            if lacking:
                raise FormatError(f"{path}: lacks the arrays {lacking} that dataset.json lists (worldgen inspect "
                                  "--verify)")
        in_manifest = frame_meta or {}  # every key not in the NPZ is here
        for k in self.metadata:
            if k in npz_keys:
                out[k] = torch.from_numpy(np.asarray(npz[k]))
            else:
                out[k] = torch.tensor(ref.scene if k == "scene" else ref.frame if k == "frame" else in_manifest[k],
                                      dtype=torch.int64 if k in ("scene", "frame") else torch.float64)
        exr_names = [m for m in self.modalities if MODALITIES[m].file == "exr"]
        if version == 1 and exr_names:
            self._read(ref.shard, f"{stem}.exr")  # checksum before decoding
            exr = self.root / SHARDS_DIR / ref.shard / f"{stem}.exr"
            arrays = _decoding(exr, lambda: decode_exr(read_exr(exr), exr_names, 1))
            out.update({m: _to_tensor(arrays[m]) for m in exr_names})
        elif exr_names:
            for m in exr_names:
                name = exr_name(stem, m, version)
                path = os.path.join(self._dirs[ref.shard], name)
                channels = _decoding(path, read_channels, path, self._read(ref.shard, name))
                out[m] = _planes_tensor([channels[c] for c in MODALITIES[m].exr_channels(version)], MODALITIES[m])
        for m in self.modalities:
            if MODALITIES[m].file == "npz":
                out[m] = _to_tensor(npz[m]) if MODALITIES[m].layout == "image" else _array_tensor(npz[m])
        return {k: out[k] for k in (*self.metadata, *self.modalities)}


def _npz_arrays(data, keys: list[str]) -> dict[str, np.ndarray]:
    """The requested arrays the NPZ holds (the caller names what is lacking)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in keys if k in z.files}


def _decoding(path, decode, *args):
    """``decode(*args)``; whatever a damaged file makes the decoder raise becomes a FormatError naming ``path``.

    With ``verify=False`` no checksum stops a corrupt file first, and decoders raise anything
    (``BadZipFile``, ``ValueError: Invalid part index``, ``KeyError``, ``RuntimeError``).
    """
    try:
        return decode(*args)
    except FormatError:
        raise
    except Exception as e:
        raise FormatError(f"{path}: cannot decode ({type(e).__name__}: {e}); worldgen inspect --verify") from None


def _select_cameras(root: Path, meta: dict, modalities: list[str], wanted) -> list[str]:
    """Cameras to read: ``wanted`` (each must hold every modality), else all that hold every modality."""
    held = {c["name"]: {m["name"] for m in c.get("modalities", meta["modalities"])} for c in meta["cameras"]}
    if wanted is not None:
        for name in wanted:
            if name not in held:
                raise ValueError(f"{root}: no camera {name!r} (it has {sorted(held)})")
            missing = sorted(set(modalities) - held[name])
            if missing:
                raise ValueError(f"{root}: camera {name!r} has no {missing}")
        return list(wanted)
    names = [n for n, mods in held.items() if set(modalities) <= mods]
    if not names:
        raise ValueError(f"{root}: no camera holds all of {list(modalities)}")
    return names


def stereo_pairs(meta: dict) -> list[tuple[str, str]]:
    """(left, right) camera names of every stereo pair in dataset.json."""
    return [(c["name"], c["stereo"]["partner"]) for c in meta["cameras"]
            if c.get("stereo", {}).get("side") == "left"]


def _array_tensor(arr: np.ndarray) -> torch.Tensor:
    """A sensor array as stored; unsigned types widened to what torch computes with."""
    arr = np.asarray(arr)
    if arr.dtype == np.uint32:
        arr = arr.astype(np.int64)
    elif arr.dtype == np.uint16:
        arr = arr.astype(np.int32)
    return torch.from_numpy(np.ascontiguousarray(arr))


def _planes_tensor(planes: list[np.ndarray], mod) -> torch.Tensor:
    """C x H x W tensor of the modality's dtype (ids int64) from (H, W) planes: one copy, straight from the file."""
    dtype = np.int64 if mod.dtype == "uint32" else np.dtype(mod.dtype)
    out = np.empty((len(planes),) + planes[0].shape, dtype)
    for k, plane in enumerate(planes):
        out[k] = plane
    return torch.from_numpy(out)


def _to_tensor(arr: np.ndarray) -> torch.Tensor:
    if arr.dtype == np.uint32:
        arr = arr.astype(np.int64)
    t = torch.from_numpy(np.ascontiguousarray(arr))
    return t.unsqueeze(0) if t.ndim == 2 else t.permute(2, 0, 1).contiguous()


def _pairs(refs: list[SampleRef], offset: int) -> list[tuple[SampleRef, SampleRef]]:
    by_key = {(r.scene, r.camera, r.frame): r for r in refs}
    return [(r, by_key[(r.scene, r.camera, r.frame + offset)]) for r in refs
            if (r.scene, r.camera, r.frame + offset) in by_key]


def _camera_pairs(refs: list[SampleRef], pairs: list[tuple[str, str]]) -> list[tuple[SampleRef, SampleRef]]:
    by_key = {(r.scene, r.frame, r.camera): r for r in refs}
    return [(by_key[(r.scene, r.frame, a)], by_key[(r.scene, r.frame, b)]) for r in refs for a, b in pairs
            if r.camera == a and (r.scene, r.frame, b) in by_key]


def _make_pairs(reader: ShardReader, refs: list[SampleRef], pairs, offset: int, camera_pairs):
    if pairs is True or pairs == "frames":
        return _pairs(refs, offset)
    if pairs == "cameras":
        chosen = [tuple(p) for p in camera_pairs] if camera_pairs is not None else stereo_pairs(reader.meta)
        if not chosen:
            raise ValueError(f"{reader.root}: pairs='cameras' needs camera_pairs (the dataset has no stereo pair)")
        for a, b in chosen:
            for name in (a, b):
                if name not in reader.cameras:
                    raise ValueError(f"{reader.root}: camera_pairs names {name!r}, which is not read "
                                     f"(cameras read: {reader.cameras})")
        return _camera_pairs(refs, chosen)
    raise ValueError(f"pairs must be False, True/'frames' or 'cameras', got {pairs!r}")


def _pair_sample(reader: ShardReader, a: SampleRef, b: SampleRef) -> dict:
    s0, s1 = reader.read(a), reader.read(b)
    return {"frame0": s0, "frame1": s1, "T_1_0": s1["world_to_camera"] @ s0["camera_to_world"]}


class WorldGenDataset(Dataset):
    """Random access over every finished sample (or consecutive pair) of a dataset folder."""

    def __init__(self, root, modalities=None, pairs: bool | str = False, offset: int = 1, verify: bool = True,
                 metadata: tuple[str, ...] = DEFAULT_METADATA, cameras=None, camera_pairs=None):
        self.reader = ShardReader(root, modalities, verify, metadata, cameras)
        refs = [r for shard in sorted(self.reader.shards) for r in self.reader.shards[shard]]
        refs.sort(key=lambda r: (r.scene, r.camera, r.frame))
        self.items: list[Any] = _make_pairs(self.reader, refs, pairs, offset, camera_pairs) if pairs else refs
        self.pairs = bool(pairs)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        item = self.items[i]
        return _pair_sample(self.reader, *item) if self.pairs else self.reader.read(item)


class WorldGenStream(IterableDataset):
    """Shard-shuffled streaming: each epoch visits every shard once across all ranks and workers.

    Shards are permuted with ``seed + epoch`` (call :meth:`set_epoch` each epoch), dealt round-robin
    to the ``world_size x num_workers`` readers, and samples are shuffled within a shard; no sample is
    yielded twice in an epoch. ``rank``/``world_size`` default to torch.distributed's when initialised.
    """

    def __init__(self, root, modalities=None, pairs: bool | str = False, offset: int = 1, shuffle: bool = True,
                 seed: int = 0, rank: int | None = None, world_size: int | None = None, verify: bool = True,
                 metadata: tuple[str, ...] = DEFAULT_METADATA, cameras=None, camera_pairs=None):
        self.reader = ShardReader(root, modalities, verify, metadata, cameras)
        self.pairs, self.offset, self.shuffle, self.seed = pairs, offset, shuffle, seed
        self.camera_pairs = camera_pairs
        if pairs:  # fail now on bad pair arguments, not inside a worker
            _make_pairs(self.reader, [], pairs, offset, camera_pairs)
        dist = torch.distributed.is_available() and torch.distributed.is_initialized()
        self.rank = rank if rank is not None else (torch.distributed.get_rank() if dist else 0)
        self.world_size = world_size if world_size is not None else (torch.distributed.get_world_size() if dist else 1)
        if not 0 <= self.rank < self.world_size:
            raise ValueError(f"rank {self.rank} is outside world_size {self.world_size}")
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def my_shards(self) -> list[str]:
        info = get_worker_info()
        workers, worker = (info.num_workers, info.id) if info is not None else (1, 0)
        shards = sorted(self.reader.shards)
        if self.shuffle:
            order = np.random.default_rng([self.seed, self.epoch]).permutation(len(shards))
            shards = [shards[i] for i in order]
        reader_id = self.rank * workers + worker
        return shards[reader_id::self.world_size * workers]

    def __iter__(self):
        info = get_worker_info()
        rng = np.random.default_rng([self.seed, self.epoch, self.rank, info.id if info is not None else 0])
        for shard in self.my_shards():
            refs = sorted(self.reader.shards[shard], key=lambda r: (r.scene, r.camera, r.frame))
            items: list[Any] = (_make_pairs(self.reader, refs, self.pairs, self.offset, self.camera_pairs)
                                if self.pairs else refs)
            order = rng.permutation(len(items)) if self.shuffle else range(len(items))
            for i in order:
                item = items[i]
                yield _pair_sample(self.reader, *item) if self.pairs else self.reader.read(item)
