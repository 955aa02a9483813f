"""The shard index: which shards are finished and which samples they hold, without reading every manifest.

A dataset of 10^6 shards cannot be opened by reading 10^6 manifests (minutes on an object store). The
index is a handful of segment files ``index/segment-<sha256>.npy`` (docs/FORMAT.md "Shard index"), each
one NPY table with a row per sample (a shard without samples has one row of camera -1), named by the
sha256 of its own bytes, so a reader checks it without a seal of its own and ignores a partial or edited
one; it is used in place (``np.frombuffer``), which is what makes 10^6 rows open in milliseconds. The
render driver (one process; Dask workers never touch the index) writes a new segment every
:data:`FLUSH_EVERY` finished shards and, at the end of a run, one segment holding everything, then
removes the segments it covers: object stores have no append, and new immutable files plus deletions
are the only updates that are safe against concurrent readers.

The index is an accelerator; the manifests stay the truth. Each row names its shard's manifest by the
manifest's own checksum (its first 8 bytes), so a reader that opens the manifest later (the loader does, lazily, on the
first read of a shard) sees a stale row and refuses it (:class:`StaleIndex`). Shards the index does not
list are looked up by their manifests, so a missing, stale or partial index only costs time. ``worldgen
inspect --verify`` checks every row against its manifest; ``worldgen inspect --reindex`` rewrites the
index from the manifests (v1 datasets, datasets written by ``flybench``, an interrupted render).
"""

from __future__ import annotations

import ast
import hashlib
import io
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .format import SHARDS_DIR, FormatError, atomic_write_bytes, load_manifest, plan_of, shard_name

INDEX_DIR = "index"
INDEX_VERSION = 1
FLUSH_EVERY = 4096  # shards per intermediate segment: a killed render loses at most this much index
FLUSH_SECONDS = 300.0  # ... or this much time
_SEGMENT = re.compile(r"^segment-([0-9a-f]{64})\.npy$")
ROW = np.dtype([("shard", "<i4"), ("manifest", "<u8"), ("scene", "<i4"), ("camera", "<i2"), ("frame", "<i4")])
_MAGIC = b"\x93NUMPY\x01\x00"


class StaleIndex(FormatError):
    """An index row disagrees with its shard's manifest (the manifest wins)."""


@dataclass
class Index:
    """Finished shards and their samples. ``shards``/``digests``/``counts`` are sorted by shard; the samples
    of ``shards[k]`` are rows ``starts[k] : starts[k] + counts[k]`` of ``scenes``/``cameras``/``frames``
    (``cameras`` indexes dataset.json's ``cameras``), in manifest order."""

    shards: np.ndarray  # int (n,)
    digests: np.ndarray  # uint64 (n,): the first 8 bytes of the manifest's checksum, big-endian
    counts: np.ndarray  # int (n,)
    scenes: np.ndarray  # int (m,)
    cameras: np.ndarray  # int16 (m,)
    frames: np.ndarray  # int (m,)

    @property
    def starts(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.counts)[:-1]]).astype(np.int64) if len(self.counts) else self.counts

    @classmethod
    def empty(cls) -> Index:
        return cls(
            np.zeros(0, np.int64),
            np.zeros(0, np.uint64),
            np.zeros(0, np.int64),
            np.zeros(0, np.int64),
            np.zeros(0, np.int16),
            np.zeros(0, np.int64),
        )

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
        starts = np.concatenate(
            [p.starts + off for p, off in zip(parts, np.cumsum([0] + [len(p.scenes) for p in parts]))]
        )
        order = np.lexsort((digests, shards))
        shards, digests, counts, starts = shards[order], digests[order], counts[order], starts[order]
        first = np.concatenate([[True], shards[1:] != shards[:-1]])
        same = np.concatenate([[True], digests[1:] == digests[:-1]])
        conflict = np.zeros(len(shards), bool)
        conflict[np.flatnonzero(~same & ~first)] = True
        bad = np.unique(shards[conflict])
        keep = first & ~np.isin(shards, bad)
        rows = [np.arange(s, s + c) for s, c in zip(starts[keep], counts[keep])]
        take = np.concatenate(rows) if rows else np.zeros(0, np.int64)
        scenes, cameras, frames = (
            np.concatenate([getattr(p, a) for p in parts])[take] for a in ("scenes", "cameras", "frames")
        )
        return cls(shards[keep], digests[keep], counts[keep], scenes, cameras, frames)

    def without(self, shards) -> Index:
        """This index minus the rows of ``shards``."""
        drop = np.isin(self.shards, np.asarray(list(shards), np.int64))
        if not drop.any():
            return self
        rows = np.repeat(~drop, self.counts)
        return Index(
            self.shards[~drop],
            self.digests[~drop],
            self.counts[~drop],
            self.scenes[rows],
            self.cameras[rows],
            self.frames[rows],
        )


def manifest_rows(shard: int, manifest: dict, camera_names: list[str]) -> Index:
    """The index rows of one manifest."""
    cams = {name: k for k, name in enumerate(camera_names)}
    samples = manifest["samples"]
    return Index(
        np.array([shard], np.int64),
        np.array([manifest_digest(manifest)], np.uint64),
        np.array([len(samples)], np.int64),
        np.array([s["scene"] for s in samples], np.int64),
        np.array([cams[s["camera"]] for s in samples], np.int16),
        np.array([s["frame"] for s in samples], np.int64),
    )


def manifest_digest(manifest: dict) -> int:
    """The first 8 bytes of the manifest's seal, big-endian (0 for an unsealed v1 manifest): what a row names."""
    checksum = manifest.get("checksum")
    return int(checksum.split(":", 1)[1][:16], 16) if checksum else 0


def segment_bytes(index: Index) -> bytes:
    """The NPY table of ``index``: one :data:`ROW` per sample in shard order (same rows, same bytes)."""
    empty = index.counts == 0  # a shard without samples still needs its row: camera -1
    counts = np.where(empty, 1, index.counts)
    rows = np.zeros(int(counts.sum()), ROW)
    rows["shard"] = np.repeat(index.shards, counts)
    rows["manifest"] = np.repeat(index.digests, counts)
    real = ~np.repeat(empty, counts)
    rows["camera"] = -1
    for name, col in (("scene", index.scenes), ("camera", index.cameras), ("frame", index.frames)):
        rows[name][real] = col
    buf = io.BytesIO()
    np.lib.format.write_array(buf, rows, version=(1, 0), allow_pickle=False)
    return buf.getvalue()


def _parse_segment(data: bytes) -> Index | None:
    """The rows of a segment, used in place (no copy); None when it is not a table of :data:`ROW`."""
    if not data.startswith(_MAGIC) or len(data) < 10:
        return None
    size = int.from_bytes(data[8:10], "little")
    header = ast.literal_eval(data[10 : 10 + size].decode("latin1"))
    if np.dtype(header["descr"]) != ROW or header["fortran_order"] or len(header["shape"]) != 1:
        return None
    rows = np.frombuffer(data, ROW, count=header["shape"][0], offset=10 + size)
    shard = rows["shard"]
    if len(shard) and np.any(shard[1:] < shard[:-1]):
        return None
    new = np.ones(len(shard), bool)
    np.not_equal(shard[1:], shard[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    real = rows["camera"] >= 0
    if real.all():  # the usual case: every shard has samples; columns stay views into ``data``
        counts = np.diff(np.append(starts, len(shard)))
        return Index(shard[starts], rows["manifest"][starts], counts, rows["scene"], rows["camera"], rows["frame"])
    counts = np.add.reduceat(real.astype(np.int64), starts) if len(starts) else np.zeros(0, np.int64)
    return Index(
        shard[starts], rows["manifest"][starts], counts, rows["scene"][real], rows["camera"][real], rows["frame"][real]
    )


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
            part = _parse_segment(data)
        except (ValueError, KeyError, TypeError, SyntaxError):
            continue
        if part is not None:
            parts.append(part)
    index = Index.concat(parts)
    if not plan_of(meta).holds(index.shards) or int(index.cameras.max(initial=0)) >= len(meta["cameras"]):
        return Index.empty()  # rows outside the plan: not this dataset's index
    return index


def write_segment(root, index: Index):
    """Write ``index`` as one new segment; returns its path (nothing is written for an empty index)."""
    if not len(index.shards):
        return None
    data = segment_bytes(index)
    folder = root / INDEX_DIR
    if isinstance(folder, Path):
        folder.mkdir(exist_ok=True)
    path = folder / f"segment-{hashlib.sha256(data).hexdigest()}.npy"
    atomic_write_bytes(path, data)
    return path


def merge(root, meta: dict, extra: list[Index] = ()) -> Index:
    """Rewrite the index as one segment holding every existing row plus ``extra``, then remove the segments
    it replaces (written first, removed after: a reader never sees fewer rows than before)."""
    old = segments(root)
    parts = [load_index(root, meta)] + list(extra)
    index = Index.concat(parts)
    new = write_segment(root, index)
    for path in old:
        if path != new:
            _remove(path)
    return index


def rebuild(root, meta: dict) -> Index:
    """The index written afresh from every finished shard's manifest (the truth); old segments removed."""
    names = [c["name"] for c in meta["cameras"]]
    parts = []
    for k in plan_of(meta).numbers.tolist():
        manifest = load_manifest(root / SHARDS_DIR / shard_name(k))
        if manifest is not None:
            parts.append(manifest_rows(k, manifest, names))
    old = segments(root)
    index = Index.concat(parts)
    new = write_segment(root, index)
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
            write_segment(self.root, part)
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
