"""PyTorch access to WorldGen shards: random access and shard-shuffled streaming.

Both datasets read only the shard format (docs/FORMAT.md), v3, v2 or v1. Each file is hashed against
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

import io
import mmap
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from .exr import uncompressed_view
from .format import (
    DATASET_FILE,
    MANIFEST_FILE,
    MODALITIES,
    SHARDS_DIR,
    FormatError,
    decode_exr,
    exr_name,
    load_dataset_json,
    load_manifest,
    matches_entry,
    plan_of,
    read_exr,
    sample_stem,
    shard_name,
)
from .index import INDEX_DIR, Index, StaleIndex, load_index, manifest_digest, manifest_rows
from .storage import Location, RemotePath, location

# Fixed-size metadata, batched by the default collate; per-object arrays (variable length) on request.
DEFAULT_METADATA = ("scene", "frame", "timestamp", "K", "camera_to_world", "world_to_camera")
OBJECT_METADATA = ("object_ids", "object_classes", "object_poses")
# The numeric per-scene keys of the task generators (docs/FORMAT.md "Task scenes"), on request; a frame
# without a requested key (another generator's dataset) raises FormatError naming the file and the key.
TASK_METADATA = (
    "start",
    "goal",
    "robot_radius",
    "gap_polygons",
    "gap_polygon_offsets",
    "gap_circle_centres",
    "gap_circle_radii",
    "gap_clearance",
    "gap_wall_plane",
    "obstacle_ids",
    "obstacle_positions",
    "obstacle_radii",
    "obstacle_heights",
    "obstacle_extents",
    "obstacle_yaws",
    "corridor",
    "throw_ids",
    "throw_launch_times",
    "throw_launch_positions",
    "throw_launch_velocities",
    "throw_gravity",
    "throw_closest_times",
    "throw_closest_points",
    "throw_closest_distances",
    "throw_hit",
    "body_radius",
    "hover_position",
)


@dataclass(frozen=True)
class SampleRef:
    shard: str
    scene: int
    camera: str
    frame: int
    files: tuple[str, ...]


class ShardReader:
    """Reads samples of one dataset (a folder or an fsspec URL), verifying each file once per process.

    Opening reads dataset.json and the shard index (worldgen.index) only; shards the index does not list are
    looked up by their manifests. A shard's manifest (the truth) is read the first time one of its samples
    is, and must agree with its index row (else :class:`~worldgen.index.StaleIndex`).
    """

    def __init__(
        self,
        root: str | Path,
        modalities: list[str] | tuple[str, ...] | None = None,
        verify: bool = True,
        metadata: tuple[str, ...] = DEFAULT_METADATA,
        cameras: list[str] | tuple[str, ...] | None = None,
    ):
        self.root = location(root)
        self._remote = isinstance(self.root, RemotePath)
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
        self.camera_names = [c["name"] for c in self.meta["cameras"]]
        self.verify = verify
        self._shards_dir = str(self.root / SHARDS_DIR)  # a shard's folder is made on demand: 10^5 Paths cost a second
        self._states: dict[str, _ShardState] = {}
        self.table = self._open_table()
        self._shard_of_row = np.repeat(self.table.shards, self.table.counts)
        self._starts = self.table.starts
        self.shards = _Shards(self)
        if not len(self.table.shards):
            raise FormatError(f"{self.root}: no finished shards")
        self._verified: set[str] = set()

    def _dir(self, shard: str, name: str) -> str:
        """The path (or URL) of file ``name`` of ``shard``, as error messages name it."""
        return f"{self._shards_dir}/{shard}/{name}"

    def _open_table(self) -> Index:
        """Every finished shard's samples: the index's rows, plus the manifests of planned shards it lacks."""
        plan = plan_of(self.meta, self.root / DATASET_FILE)  # first: a malformed plan is named by its file
        index = load_index(self.root, self.meta)
        parts = [index]
        for k in plan.missing(index.shards).tolist():
            sid = shard_name(k)
            manifest = load_manifest(self.root / SHARDS_DIR / sid)
            if manifest is not None:  # else unfinished: does not exist for readers
                parts.append(manifest_rows(k, manifest, self.camera_names))
                self._states[sid] = _ShardState.of(sid, manifest)
        return Index.concat(parts)

    def _state(self, sid: str) -> _ShardState:
        """The shard's manifest tables, read on first use and checked against its index row."""
        state = self._states.get(sid)
        if state is None:
            manifest = load_manifest(self.root / SHARDS_DIR / sid)
            if manifest is None:
                raise FormatError(
                    f"{self._dir(sid, MANIFEST_FILE)}: missing (the shard index lists the shard; "
                    f"worldgen inspect --reindex)"
                )
            pos = int(np.searchsorted(self.table.shards, int(sid)))
            if manifest_digest(manifest) != int(self.table.digests[pos]):
                rows = manifest_rows(int(sid), manifest, self.camera_names)
                start, count = int(self._starts[pos]), int(self.table.counts[pos])
                if count != rows.counts[0] or not all(
                    np.array_equal(getattr(rows, a), getattr(self.table, a)[start : start + count])
                    for a in ("scenes", "cameras", "frames")
                ):
                    raise StaleIndex(
                        f"{self.root / INDEX_DIR}: stale: shard {sid}'s manifest lists other samples "
                        f"(worldgen inspect {self.root} --reindex rewrites the index)"
                    )
            state = self._states[sid] = _ShardState.of(sid, manifest)
        return state

    def ref(self, row: int) -> SampleRef:
        """The sample at row ``row`` of :attr:`table`."""
        shard = int(self._shard_of_row[row])
        pos = int(np.searchsorted(self.table.shards, shard))
        return self._state(shard_name(shard)).refs[int(row - self._starts[pos])]

    def rows(self) -> np.ndarray:
        """Rows of :attr:`table` of the cameras read, in (scene, camera, frame) order."""
        t = self.table
        wanted = [self.camera_names.index(c) for c in self.cameras]
        rows = (
            np.arange(len(t.scenes))
            if len(wanted) == len(self.camera_names)
            else np.flatnonzero(np.isin(t.cameras, wanted))
        )
        keys = _sample_keys(
            t.scenes[rows],
            _camera_rank(self.camera_names)[t.cameras[rows]],
            t.frames[rows],
            len(self.camera_names),
            int(t.frames.max(initial=0)) + 1,
        )
        if len(keys) > 1 and np.any(keys[1:] < keys[:-1]):  # index rows come in shard order, usually sorted already
            rows = rows[np.argsort(keys, kind="stable")]
        return rows

    def _read(self, shard: str, name: str) -> np.ndarray:
        """The file's bytes, memory-mapped (read-only uint8), checked against the manifest once per process.

        The size is compared with the manifest before mapping, so a truncated file is an error, not a crash.
        """
        path = self._dir(shard, name)
        entry = self._state(shard).files.get(name)
        if self._remote:
            return self._fetch(shard, name, path, entry)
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
            if not matches_entry(data.data, entry):
                raise FormatError(f"{path}: checksum mismatch, the shard is corrupt (worldgen inspect --verify)")
            self._verified.add(key)
        return data

    def _fetch(self, shard: str, name: str, path: str, entry: dict | None) -> np.ndarray:
        """:meth:`_read` for an object store: one GET of the whole object, checked the same way."""
        try:
            raw = (self.root / SHARDS_DIR / shard / name).read_bytes()
        except FileNotFoundError:
            raise FormatError(f"{path}: missing (listed in the shard manifest)") from None
        except OSError as e:
            raise FormatError(f"{path}: unreadable: {e.strerror or e}") from None
        if entry is None or len(raw) != entry["bytes"] or not raw:
            raise FormatError(f"{path}: checksum mismatch, the shard is corrupt (worldgen inspect --verify)")
        key = f"{shard}/{name}"
        if self.verify and key not in self._verified:
            if not matches_entry(raw, entry):
                raise FormatError(f"{path}: checksum mismatch, the shard is corrupt (worldgen inspect --verify)")
            self._verified.add(key)
        return np.frombuffer(raw, np.uint8)

    def _decode_exr(self, path: str, data: np.ndarray) -> dict[str, np.ndarray]:
        """Every channel of a compressed (or v1) EXR: OpenEXR reads files, so a remote one goes via a temp file."""
        if not self._remote:
            return read_exr(path)
        with tempfile.NamedTemporaryFile(suffix=".exr") as f:
            f.write(data.tobytes())
            f.flush()
            return read_exr(f.name)

    def read(self, ref: SampleRef) -> dict[str, torch.Tensor]:
        stem = sample_stem(ref.scene, ref.camera, ref.frame)
        state = self._state(ref.shard)
        version = state.version
        frame_meta = state.frame_meta.get((ref.scene, ref.camera, ref.frame))
        npz_keys = [m for m in self.modalities if MODALITIES[m].file == "npz"]
        npz_keys += [k for k in self.metadata if frame_meta is None or k in OBJECT_METADATA or k in TASK_METADATA]
        out: dict[str, torch.Tensor] = {}
        if npz_keys:
            path = self._dir(ref.shard, f"{stem}.npz")
            npz = _decoding(path, _npz_arrays, self._read(ref.shard, f"{stem}.npz"), npz_keys)
            lacking = [k for k in self.metadata if k in npz_keys and k not in npz]
            if lacking:
                raise FormatError(f"{path}: no metadata {lacking} (not a task dataset of that kind?)")
            lacking = [k for k in npz_keys if k not in npz]
            if lacking:
                raise FormatError(
                    f"{path}: lacks the arrays {lacking} that dataset.json lists (worldgen inspect --verify)"
                )
        in_manifest = frame_meta or {}  # every key not in the NPZ is here
        for k in self.metadata:
            if k in npz_keys:
                out[k] = torch.from_numpy(np.asarray(npz[k]))
            else:
                out[k] = torch.tensor(
                    ref.scene if k == "scene" else ref.frame if k == "frame" else in_manifest[k],
                    dtype=torch.int64 if k in ("scene", "frame") else torch.float64,
                )
        exr_names = [m for m in self.modalities if MODALITIES[m].file == "exr"]
        if version == 1 and exr_names:
            data = self._read(ref.shard, f"{stem}.exr")  # checksum before decoding
            exr = self._dir(ref.shard, f"{stem}.exr")
            arrays = _decoding(exr, lambda: decode_exr(self._decode_exr(exr, data), exr_names, 1))
            out.update({m: _to_tensor(arrays[m]) for m in exr_names})
        elif exr_names:
            for m in exr_names:
                name = exr_name(stem, m, version)
                path = self._dir(ref.shard, name)
                data = self._read(ref.shard, name)
                channels = _decoding(
                    path, lambda path=path, data=data: uncompressed_view(data) or self._decode_exr(path, data)
                )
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


def _select_cameras(root: Location, meta: dict, modalities: list[str], wanted) -> list[str]:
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
    return [(c["name"], c["stereo"]["partner"]) for c in meta["cameras"] if c.get("stereo", {}).get("side") == "left"]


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
    return [
        (r, by_key[(r.scene, r.camera, r.frame + offset)])
        for r in refs
        if (r.scene, r.camera, r.frame + offset) in by_key
    ]


def _camera_pairs(refs: list[SampleRef], pairs: list[tuple[str, str]]) -> list[tuple[SampleRef, SampleRef]]:
    by_key = {(r.scene, r.frame, r.camera): r for r in refs}
    return [
        (by_key[(r.scene, r.frame, a)], by_key[(r.scene, r.frame, b)])
        for r in refs
        for a, b in pairs
        if r.camera == a and (r.scene, r.frame, b) in by_key
    ]


def _chosen_camera_pairs(reader: ShardReader, camera_pairs) -> list[tuple[str, str]]:
    chosen = [tuple(p) for p in camera_pairs] if camera_pairs is not None else stereo_pairs(reader.meta)
    if not chosen:
        raise ValueError(f"{reader.root}: pairs='cameras' needs camera_pairs (the dataset has no stereo pair)")
    for a, b in chosen:
        for name in (a, b):
            if name not in reader.cameras:
                raise ValueError(
                    f"{reader.root}: camera_pairs names {name!r}, which is not read (cameras read: {reader.cameras})"
                )
    return chosen


def _check_pairs(pairs) -> None:
    if not (pairs is True or pairs in ("frames", "cameras")):
        raise ValueError(f"pairs must be False, True/'frames' or 'cameras', got {pairs!r}")


def _make_pairs(reader: ShardReader, refs: list[SampleRef], pairs, offset: int, camera_pairs):
    _check_pairs(pairs)
    if pairs == "cameras":
        return _camera_pairs(refs, _chosen_camera_pairs(reader, camera_pairs))
    return _pairs(refs, offset)


def _row_pairs(reader: ShardReader, rows: np.ndarray, pairs, offset: int, camera_pairs) -> np.ndarray:
    """:func:`_make_pairs` over table rows (sorted by scene, camera, frame), vectorised: (n, 2) rows, in the
    same order, without reading a manifest."""
    _check_pairs(pairs)
    t = reader.table
    rank = _camera_rank(reader.camera_names)
    scenes, cams, frames = t.scenes[rows].astype(np.int64), t.cameras[rows], t.frames[rows].astype(np.int64)
    span = int(frames.max(initial=0)) + abs(offset) + 1
    cols = len(reader.camera_names)

    def key(scene, cam_rank, frame):
        return _sample_keys(scene, cam_rank, frame, cols, span)

    keys = key(scenes, rank[cams], frames)  # ascending: rows are sorted by exactly this

    def find(targets, ok):  # (is the partner there, its position in rows)
        if not len(keys):
            return np.zeros(len(targets), bool), np.zeros(len(targets), np.int64)
        pos = np.minimum(np.searchsorted(keys, targets), len(keys) - 1)
        return ok & (keys[pos] == targets), pos

    if pairs != "cameras":
        found, pos = find(key(scenes, rank[cams], frames + offset), (frames + offset >= 0))
        return np.stack([rows[found], rows[pos[found]]], axis=1)
    chosen = _chosen_camera_pairs(reader, camera_pairs)
    parts, order = [], []
    for p, (a, b) in enumerate(chosen):
        ia, ib = reader.camera_names.index(a), reader.camera_names.index(b)
        found, pos = find(key(scenes, np.full_like(cams, rank[ib]), frames), cams == ia)
        parts.append(np.stack([rows[found], rows[pos[found]]], axis=1))
        order.append(np.stack([np.flatnonzero(found), np.full(int(found.sum()), p)], axis=1))
    out, order = np.concatenate(parts), np.concatenate(order)
    return out[np.lexsort((order[:, 1], order[:, 0]))]


def _pair_sample(reader: ShardReader, a: SampleRef, b: SampleRef) -> dict:
    s0, s1 = reader.read(a), reader.read(b)
    return {"frame0": s0, "frame1": s1, "T_1_0": s1["world_to_camera"] @ s0["camera_to_world"]}


def _sample_keys(scenes, ranks, frames, cameras: int, span: int) -> np.ndarray:
    """One int64 per sample that orders like (scene, camera rank, frame): ``span`` exceeds every frame."""
    return (scenes.astype(np.int64) * cameras + ranks) * span + frames


def _camera_rank(names: list[str]) -> np.ndarray:
    """Each camera's position in name order (samples are ordered by camera name, as ever)."""
    return np.argsort(np.argsort(np.array(names, dtype=object), kind="stable"), kind="stable")


@dataclass
class _ShardState:
    """One shard's manifest tables: its samples (all cameras, manifest order), files and frame metadata."""

    refs: list[SampleRef]
    files: dict[str, dict]
    version: int
    frame_meta: dict[tuple, dict]  # (scene, camera, frame) -> manifest metadata (v2)

    @classmethod
    def of(cls, sid: str, manifest: dict) -> _ShardState:
        samples = manifest["samples"]
        return cls(
            [SampleRef(sid, s["scene"], s["camera"], s["frame"], tuple(s["files"])) for s in samples],
            manifest["files"],
            manifest.get("format_version", 1),
            {(s["scene"], s["camera"], s["frame"]): s["metadata"] for s in samples if "metadata" in s},
        )


class _Shards(Mapping):
    """``reader.shards``: finished shard id -> its samples of the cameras read; a manifest is read on access."""

    def __init__(self, reader: ShardReader):
        self._reader = reader

    def __len__(self) -> int:
        return len(self._reader.table.shards)

    def __iter__(self):
        return (shard_name(k) for k in self._reader.table.shards.tolist())

    def __contains__(self, sid) -> bool:
        if not isinstance(sid, str) or not sid.isdigit():
            return False
        pos = np.searchsorted(self._reader.table.shards, int(sid))
        return bool(pos < len(self) and int(self._reader.table.shards[pos]) == int(sid))

    def __getitem__(self, sid: str) -> list[SampleRef]:
        if sid not in self:
            raise KeyError(sid)
        return [r for r in self._reader._state(sid).refs if r.camera in self._reader.cameras]


class _Items(Sequence):
    """``dataset.items``: the samples (or pairs) in order, as SampleRefs made on access from table rows."""

    def __init__(self, reader: ShardReader, rows: np.ndarray):
        self._reader, self._rows = reader, rows

    def __len__(self) -> int:
        return len(self._rows)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        row = self._rows[i]
        return self._reader.ref(int(row)) if row.ndim == 0 else tuple(self._reader.ref(int(r)) for r in row)


class WorldGenDataset(Dataset):
    """Random access over every finished sample (or consecutive pair) of a dataset (folder or URL).

    Opening costs dataset.json and the shard index, not one manifest per shard (worldgen.index)."""

    def __init__(
        self,
        root,
        modalities=None,
        pairs: bool | str = False,
        offset: int = 1,
        verify: bool = True,
        metadata: tuple[str, ...] = DEFAULT_METADATA,
        cameras=None,
        camera_pairs=None,
    ):
        self.reader = ShardReader(root, modalities, verify, metadata, cameras)
        rows = self.reader.rows()
        self.items = _Items(self.reader, _row_pairs(self.reader, rows, pairs, offset, camera_pairs) if pairs else rows)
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

    def __init__(
        self,
        root,
        modalities=None,
        pairs: bool | str = False,
        offset: int = 1,
        shuffle: bool = True,
        seed: int = 0,
        rank: int | None = None,
        world_size: int | None = None,
        verify: bool = True,
        metadata: tuple[str, ...] = DEFAULT_METADATA,
        cameras=None,
        camera_pairs=None,
    ):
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
        shards = self.reader.table.shards  # sorted
        if self.shuffle:
            shards = shards[np.random.default_rng([self.seed, self.epoch]).permutation(len(shards))]
        reader_id = self.rank * workers + worker
        return [shard_name(k) for k in shards[reader_id :: self.world_size * workers].tolist()]

    def __iter__(self):
        info = get_worker_info()
        rng = np.random.default_rng([self.seed, self.epoch, self.rank, info.id if info is not None else 0])
        for shard in self.my_shards():
            refs = sorted(self.reader.shards[shard], key=lambda r: (r.scene, r.camera, r.frame))
            items: list[Any] = (
                _make_pairs(self.reader, refs, self.pairs, self.offset, self.camera_pairs) if self.pairs else refs
            )
            order = rng.permutation(len(items)) if self.shuffle else range(len(items))
            for i in order:
                item = items[i]
                yield _pair_sample(self.reader, *item) if self.pairs else self.reader.read(item)
