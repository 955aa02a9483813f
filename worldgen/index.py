"""The shard index: which shards are finished and which samples they hold, without reading every manifest.

A dataset of 10^6 shards cannot be opened by reading 10^6 manifests (minutes on an object store). The
index is a handful of segment files ``index/segment-<sha256>.npz`` (docs/FORMAT.md "Shard index"), each
an uncompressed NPZ of flat arrays (one row per shard, one per sample) named by the sha256 of its own
bytes, so a reader checks it without a seal of its own and a partial or edited segment is ignored. The
render driver (one process; Dask workers never touch the index) writes a new segment every
:data:`FLUSH_EVERY` finished shards and, at the end of a run, one segment holding everything, then
removes the segments it covers: object stores have no append, and new immutable files plus deletions
are the only updates that are safe against concurrent readers.

The index is an accelerator; the manifests stay the truth. Each row names its shard's manifest by the
manifest's own checksum, so a reader that opens the manifest later (the loader does, lazily, on the
first read of a shard) sees a stale row and refuses it (:class:`StaleIndex`). Shards the index does not
list are looked up by their manifests, so a missing, stale or partial index only costs time. ``worldgen
inspect --verify`` checks every row against its manifest; ``worldgen inspect --reindex`` rewrites the
index from the manifests (v1 datasets, datasets written by ``flybench``, an interrupted render).
"""

from __future__ import annotations

import hashlib
import io
import re
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .format import SHARDS_DIR, FormatError, atomic_write_bytes, load_manifest, shard_name

INDEX_DIR = "index"
INDEX_VERSION = 1
FLUSH_EVERY = 4096  # shards per intermediate segment: a killed render loses at most this much index
FLUSH_SECONDS = 300.0  # ... or this much time
_SEGMENT = re.compile(r"^segment-([0-9a-f]{64})\.npz$")
_NO_CHECKSUM = bytes(32)  # v1 manifests carry no checksum


class StaleIndex(FormatError):
    """An index row disagrees with its shard's manifest (the manifest wins)."""


@dataclass
class Index:
    """Finished shards and their samples. ``shards``/``digests``/``counts`` are sorted by shard; the samples
    of ``shards[k]`` are rows ``starts[k] : starts[k] + counts[k]`` of ``scenes``/``cameras``/``frames``
    (``cameras`` indexes dataset.json's ``cameras``), in manifest order."""

    shards: np.ndarray  # int64 (n,)
    digests: np.ndarray  # uint8 (n, 32): the manifest's checksum
    counts: np.ndarray  # int64 (n,)
    scenes: np.ndarray  # int64 (m,)
    cameras: np.ndarray  # int16 (m,)
    frames: np.ndarray  # int64 (m,)

    @property
    def starts(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.counts)[:-1]]).astype(np.int64) if len(self.counts) else self.counts

    @classmethod
    def empty(cls) -> Index:
        return cls(np.zeros(0, np.int64), np.zeros((0, 32), np.uint8), np.zeros(0, np.int64), np.zeros(0, np.int64),
                   np.zeros(0, np.int16), np.zeros(0, np.int64))

    @classmethod
    def concat(cls, parts: list[Index]) -> Index:
        """All rows of ``parts``; a shard listed twice with one digest is kept once, with two it is dropped
        (the caller then reads its manifest)."""
        parts = [p for p in parts if len(p.shards)]
        if not parts:
            return cls.empty()
        if len(parts) == 1 and np.all(np.diff(parts[0].shards) > 0):
            return parts[0]
        shards = np.concatenate([p.shards for p in parts])
        digests = np.concatenate([p.digests for p in parts])
        counts = np.concatenate([p.counts for p in parts])
        starts = np.concatenate([p.starts + off for p, off in zip(parts, np.cumsum([0] + [len(p.scenes) for p in parts]))])
        order = np.lexsort([digests[:, k] for k in range(31, -1, -1)] + [shards])
        shards, digests, counts, starts = shards[order], digests[order], counts[order], starts[order]
        first = np.concatenate([[True], shards[1:] != shards[:-1]])
        same = np.concatenate([[True], np.all(digests[1:] == digests[:-1], axis=1)])
        conflict = np.zeros(len(shards), bool)
        conflict[np.flatnonzero(~same & ~first)] = True
        bad = np.unique(shards[conflict])
        keep = first & ~np.isin(shards, bad)
        rows = [np.arange(s, s + c) for s, c in zip(starts[keep], counts[keep])]
        take = np.concatenate(rows) if rows else np.zeros(0, np.int64)
        scenes, cameras, frames = (np.concatenate([getattr(p, a) for p in parts])[take]
                                   for a in ("scenes", "cameras", "frames"))
        return cls(shards[keep], digests[keep], counts[keep], scenes, cameras, frames)

    def without(self, shards) -> Index:
        """This index minus the rows of ``shards``."""
        drop = np.isin(self.shards, np.asarray(list(shards), np.int64))
        if not drop.any():
            return self
        rows = np.repeat(~drop, self.counts)
        return Index(self.shards[~drop], self.digests[~drop], self.counts[~drop], self.scenes[rows],
                     self.cameras[rows], self.frames[rows])


def manifest_rows(shard: int, manifest: dict, camera_names: list[str]) -> Index:
    """The index rows of one manifest."""
    cams = {name: k for k, name in enumerate(camera_names)}
    samples = manifest["samples"]
    return Index(np.array([shard], np.int64), np.frombuffer(manifest_digest(manifest), np.uint8).reshape(1, 32).copy(),
                 np.array([len(samples)], np.int64), np.array([s["scene"] for s in samples], np.int64),
                 np.array([cams[s["camera"]] for s in samples], np.int16),
                 np.array([s["frame"] for s in samples], np.int64))


def manifest_digest(manifest: dict) -> bytes:
    """The 32 bytes of the manifest's seal (zeros for an unsealed v1 manifest): what an index row names."""
    checksum = manifest.get("checksum")
    return bytes.fromhex(checksum.split(":", 1)[1]) if checksum else _NO_CHECKSUM


def segment_bytes(index: Index, spec_sha256: str) -> bytes:
    """An uncompressed NPZ (so a reader maps it without inflating) with fixed timestamps: same rows, same bytes."""
    arrays = {"index_version": np.int64(INDEX_VERSION), "spec_sha256": np.array(spec_sha256),
              "shards": index.shards.astype("<i8"), "digests": index.digests.astype(np.uint8),
              "counts": index.counts.astype("<i8"), "scenes": index.scenes.astype("<i8"),
              "cameras": index.cameras.astype("<i2"), "frames": index.frames.astype("<i8")}
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w") as f:
                np.lib.format.write_array(f, np.asarray(arrays[name]), allow_pickle=False)
    return buf.getvalue()


def _parse_segment(data: bytes, spec_sha256: str) -> Index | None:
    """The rows of a segment, or None when it is not one of this dataset's (another spec, another version)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        if int(z["index_version"]) != INDEX_VERSION or str(z["spec_sha256"]) != spec_sha256:
            return None
        index = Index(z["shards"], z["digests"], z["counts"], z["scenes"], z["cameras"], z["frames"])
    n, m = len(index.shards), len(index.scenes)
    if index.digests.shape != (n, 32) or len(index.counts) != n or int(index.counts.sum()) != m or any(
            len(a) != m for a in (index.cameras, index.frames)):
        return None
    return index


def segments(root) -> list:
    """The segment files under ``root/index`` (path objects), oldest name order."""
    folder = root / INDEX_DIR
    try:
        return [p for p in sorted(folder.iterdir()) if _SEGMENT.match(p.name)]
    except (FileNotFoundError, NotADirectoryError):
        return []


def load_index(root, meta: dict) -> Index:
    """Every valid row of the dataset's index (empty when it has none). A segment whose bytes do not match
    its name, that cannot be parsed, or belongs to another spec is skipped: the manifests are the truth."""
    parts = []
    for path in segments(root):
        try:
            data = path.read_bytes()
        except FileNotFoundError:  # removed by a merge that finished meanwhile; its rows are in the merged one
            continue
        if hashlib.sha256(data).hexdigest() != _SEGMENT.match(path.name).group(1):
            continue
        try:
            part = _parse_segment(data, meta["spec_sha256"])
        except (ValueError, KeyError, OSError, zipfile.BadZipFile):
            continue
        if part is not None:
            parts.append(part)
    index = Index.concat(parts)
    planned = len(meta["shards"])
    if len(index.shards) and (index.shards[0] < 0 or index.shards[-1] >= planned
                              or int(index.cameras.max(initial=0)) >= len(meta["cameras"])):
        return Index.empty()  # rows outside the plan: not this dataset's index
    return index


def write_segment(root, index: Index, spec_sha256: str):
    """Write ``index`` as one new segment; returns its path (nothing is written for an empty index)."""
    if not len(index.shards):
        return None
    data = segment_bytes(index, spec_sha256)
    folder = root / INDEX_DIR
    if isinstance(folder, Path):
        folder.mkdir(exist_ok=True)
    path = folder / f"segment-{hashlib.sha256(data).hexdigest()}.npz"
    atomic_write_bytes(path, data)
    return path


def merge(root, meta: dict, extra: list[Index] = ()) -> Index:
    """Rewrite the index as one segment holding every existing row plus ``extra``, then remove the segments
    it replaces (written first, removed after: a reader never sees fewer rows than before)."""
    old = segments(root)
    parts = [load_index(root, meta)] + list(extra)
    index = Index.concat(parts)
    new = write_segment(root, index, meta["spec_sha256"])
    for path in old:
        if path != new:
            _remove(path)
    return index


def rebuild(root, meta: dict) -> Index:
    """The index written afresh from every finished shard's manifest (the truth); old segments removed."""
    names = [c["name"] for c in meta["cameras"]]
    parts = []
    for k, entry in enumerate(meta["shards"]):
        manifest = load_manifest(root / SHARDS_DIR / entry["id"])
        if manifest is not None:
            parts.append(manifest_rows(k, manifest, names))
    old = segments(root)
    index = Index.concat(parts)
    new = write_segment(root, index, meta["spec_sha256"])
    for path in old:
        if path != new:
            _remove(path)
    return index


def _remove(path) -> None:
    if isinstance(path, Path):
        path.unlink(missing_ok=True)
    else:
        path.fs.rm_file(path.path)


class IndexWriter:
    """Collects the rows of shards as they finish (in the render driver) and writes them as segments."""

    def __init__(self, root, meta: dict):
        self.root, self.meta = root, meta
        self.names = [c["name"] for c in meta["cameras"]]
        self.pending: list[Index] = []
        self.written: list[Index] = []
        self.last = time.monotonic()

    def add(self, shard: int, manifest: dict) -> None:
        self.pending.append(manifest_rows(shard, manifest, self.names))
        if len(self.pending) >= FLUSH_EVERY or time.monotonic() - self.last > FLUSH_SECONDS:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            part = Index.concat(self.pending)
            write_segment(self.root, part, self.meta["spec_sha256"])
            self.written.append(part)
            self.pending = []
        self.last = time.monotonic()

    def finish(self, finished: list[int]) -> Index:
        """Merge everything into one segment; finished shards that no row covers (an earlier run died before
        flushing) are read from their manifests first, so a complete render leaves a complete index."""
        self.flush()
        index = load_index(self.root, self.meta)
        missing = sorted(set(finished) - set(index.shards.tolist()))
        extra = []
        for k in missing:
            manifest = load_manifest(self.root / SHARDS_DIR / shard_name(k))
            if manifest is not None:
                extra.append(manifest_rows(k, manifest, self.names))
        return merge(self.root, self.meta, extra)
