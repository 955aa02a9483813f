"""The shard writer: the only code that writes dataset files; it turns samples into a published shard.

Samples come from :mod:`worldgen.pipeline` (generation, rendering, sensors: all in memory); this
module only writes them, seals them and publishes the shard.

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

import errno
import fcntl
import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .buffers import PAGE, PageBuffers
from .format import (
    DATASET_FILE,
    FILE_DIGEST,
    MANIFEST_FILE,
    SHARD_VERSION,
    SHARDS_DIR,
    FormatError,
    digest_bytes,
    digest_stream,
    encode_frame,
    load_dataset_json,
    load_manifest,
    seal_json,
    shard_name,
    verify_shard,
    write_json,
)
from .index import load_index, manifest_rows, merge
from .pipeline import Sample, dataset_metadata, frame_metadata, scenes_of, shard_count, shard_samples
from .spec import Spec
from .storage import Location, RemotePath, location, scratch_folder, upload_folder

# dataset_metadata, frame_metadata, scenes_of and shard_count live in worldgen.pipeline; they stay importable
# from here because the job runner, the closed loop's store and many tests name them as writer's.
__all__ = [
    "check_target",
    "clean_debris",
    "create_file",
    "damaged_shards",
    "dataset_metadata",
    "discard_shard",
    "encode_reusing",
    "frame_metadata",
    "pending_shards",
    "prepare",
    "publish",
    "publish_shard",
    "sample_entry",
    "scenes_of",
    "seal_files",
    "sync_files",
    "shard_count",
    "write_samples",
    "write_shard",
]


def sample_entry(meta: dict[str, np.ndarray], files: list[str]) -> dict:
    """A manifest ``samples`` entry: the sample's files plus its fixed-size metadata, so a loader need not
    open the NPZ for it (exact: JSON floats round-trip float64)."""
    return {
        "scene": int(meta["scene"]),
        "camera": str(meta["camera"]),
        "frame": int(meta["frame"]),
        "files": files,
        "metadata": {k: np.asarray(meta[k]).tolist() for k in ("timestamp", "K", "camera_to_world", "world_to_camera")},
    }


def seal_files(folder: Path, files: Iterable[str | tuple[str, Any]], sync: bool = True) -> dict[str, dict]:
    """Write (or read) each file and return its manifest entry ``{blake3, bytes}``. A ``(name, data)`` item is
    written here from ``data`` (bytes-like, :func:`create_file`) and hashed from memory; a name is a file already
    in ``folder``, hashed by one read from the page cache (:func:`worldgen.format.digest_stream`). With ``sync``
    each file is fsynced here; without, the caller fsyncs them later (:func:`sync_files`).

    A file's pages then leave the page cache (``POSIX_FADV_DONTNEED``; a dirty page's writeback starts): a
    dataset is written once and read later, and a page cache that only grows makes every write take fresh
    pages from the kernel, which costs several times the copy itself (on a VM whose memory is backed on first
    touch, 7-16x the CPU time of writing into dropped pages: ``bench/bench_page_cache.py``); dropped pages are
    reused by the next files.
    """
    entries = {}
    for item in files:
        name, data = (item, None) if isinstance(item, str) else item
        if data is None:
            fd = os.open(folder / name, os.O_RDONLY)
            with open(fd, "rb", buffering=0, closefd=False) as f:
                digest, size = digest_stream(f)
        else:
            view = memoryview(data).cast("B")
            fd = create_file(folder / name, view)
            digest, size = digest_bytes(view), len(view)
        _let_go(fd, sync)
        entries[name] = {FILE_DIGEST: digest, "bytes": size}
    return entries


def sync_files(folder: Path, names: Iterable[str]) -> None:
    """fsync files :func:`seal_files` wrote without it (and let their pages go), all at once: the shard's end."""
    for name in names:
        _let_go(os.open(folder / name, os.O_RDONLY), sync=True)


def _let_go(fd: int, sync: bool) -> None:
    """fsync ``fd`` if ``sync``, drop its pages from the page cache (see :func:`seal_files`), and close it."""
    try:
        if sync:
            os.fsync(fd)
        if hasattr(os, "posix_fadvise"):
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


_O_DIRECT = getattr(os, "O_DIRECT", 0)


def create_file(path: Path, view: memoryview) -> int:
    """Create ``path`` holding ``view``'s bytes and return its open descriptor (not yet fsynced).

    A page-aligned buffer (:class:`worldgen.buffers.PageBuffers`) has its whole pages written with ``O_DIRECT``,
    straight from the buffer to the disk, and only the last partial page through the page cache: no copy into
    the cache, no cache pages to take and drop, no writeback thread (writing and fsyncing a 16 MB file took
    0.9-1.8 ms of CPU against 7.1-7.6 ms buffered with its pages dropped: ``bench/bench_page_cache.py``). Where
    the file system refuses ``O_DIRECT`` (tmpfs, some network file systems) or the buffer is not aligned, it is a
    plain write.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC
    head = len(view) - len(view) % PAGE if _O_DIRECT and _page_aligned(view) else 0
    fd = -1
    if head:
        try:
            fd = os.open(path, flags | _O_DIRECT, 0o644)
            _write_all(fd, view[:head])
        except OSError as e:
            if e.errno != errno.EINVAL:
                raise
            if fd >= 0:
                os.close(fd)
            fd, head = -1, 0
    if fd < 0:
        fd = os.open(path, flags, 0o644)
    else:
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~_O_DIRECT)  # the tail is not a whole page
    try:
        _write_all(fd, view[head:])
    except BaseException:
        os.close(fd)
        raise
    return fd


def _page_aligned(view: memoryview) -> bool:
    # the buffer's address from NumPy's array interface: ``.ctypes`` builds ctypes objects, some kept (tracemalloc)
    return len(view) > 0 and np.frombuffer(view, np.uint8).__array_interface__["data"][0] % PAGE == 0


def _write_all(fd: int, view: memoryview) -> None:
    done = 0
    while done < len(view):
        done += os.write(fd, view[done:])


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
        raise FileExistsError(
            f"{out}: holds a dataset of another spec (sha256 {str(old)[:12]}, this spec "
            f"{meta['spec_sha256'][:12]}); choose a new --out"
        )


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
    """Shards with no manifest yet: the work a (re)run still has to do.

    One listing of ``shards/`` first, so only the folders that exist are opened: a fresh run of a
    million shards, or one on an object store, does not ask for a million absent manifests."""
    shards = out / SHARDS_DIR
    present = {p.name for p in shards.iterdir()} if shards.is_dir() else set()
    return [
        i
        for i in range(shard_count(spec))
        if shard_name(i) not in present or load_manifest(shards / shard_name(i)) is None
    ]


def damaged_shards(out: Path, spec: Spec) -> dict[int, list[str]]:
    """Finished shards whose manifest or files do not check out (every file is hashed), with their problems."""
    bad = {}
    for i in range(shard_count(spec)):
        folder = out / SHARDS_DIR / shard_name(i)
        if (folder / MANIFEST_FILE).exists():
            problems = verify_shard(folder)
            if not problems and (load_manifest(folder) or {}).get("spec_sha256") != spec.sha256():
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


def write_shard(spec: Spec, shard: int, out: str | Path, rendered: Callable[[], None] | None = None) -> dict:
    """Render every scene of ``shard`` (:func:`worldgen.pipeline.shard_samples`) and publish the shard;
    ``rendered`` as in :func:`publish_shard`."""
    return write_samples(
        out,
        shard,
        scenes_of(spec, shard),
        spec.sha256(),
        shard_samples(spec, shard),
        spec.outputs.compression,
        spec.outputs.half_float,
        rendered,
    )


def write_samples(
    out: str | Path,
    shard: int,
    scenes: list[int],
    spec_sha256: str,
    samples: Iterable[Sample],
    codec: str = "none",
    half: bool = False,
    rendered: Callable[[], None] | None = None,
) -> dict:
    """Publish shard ``shard`` from ``samples``: one EXR + NPZ pair per sample, sealed into the manifest.

    ``samples`` is consumed lazily, so each sample's files are hashed while the next one renders; a
    finished shard is returned as it is, without consuming them.
    """

    def fill(tmp: Path, seal: Callable[[list], Future]) -> list[dict]:
        entries = []
        for sample in samples:
            files, give_back = encode_reusing(tmp, sample, codec, half)
            entries.append(sample_entry(sample.metadata, [name for name, _ in files]))
            seal(files).add_done_callback(give_back)  # once the files are written and hashed
        return entries

    return publish_shard(location(out), shard_name(shard), scenes, spec_sha256, fill, rendered)


# The EXR buffers of the frames in flight, reused by every shard this process writes (see worldgen.buffers).
FRAME_BUFFERS = PageBuffers()


def encode_reusing(
    folder: Path, sample: Sample, codec: str = "none", half: bool = False
) -> tuple[list[tuple[str, Any]], Callable[..., None]]:
    """:func:`worldgen.format.encode_frame` of ``sample`` with its EXR bytes laid out in :data:`FRAME_BUFFERS`:
    the files, and the call that gives those buffers back, to be made once the files are written (it takes
    and ignores one argument, so it can be the sealing Future's done callback)."""
    taken: list[np.ndarray] = []

    def take(nbytes: int) -> np.ndarray:
        taken.append(FRAME_BUFFERS.take(nbytes))
        return taken[-1]

    def give_back(_done: object = None) -> None:
        while taken:
            FRAME_BUFFERS.give(taken.pop())

    try:
        return encode_frame(folder, sample.stem, sample.arrays, sample.metadata, codec, half, take), give_back
    except BaseException:
        give_back()
        raise


def publish_shard(
    out: Location,
    shard_id: str,
    scenes: list[int],
    spec_sha256: str,
    fill: Callable[[Path, Callable[[list], Future]], list[dict]],
    rendered: Callable[[], None] | None = None,
) -> dict:
    """Publish ``shards/<shard_id>`` atomically: ``fill(tmp, seal)`` writes the files into a private folder and
    returns the samples; every file in it is checksummed into the sealed manifest, written last, and
    the folder is renamed into place. A finished shard is returned as it is (a rerun does nothing);
    an exception leaves nothing behind. The one way shards appear: the renderer and the closed loop use it.
    On an object store ``tmp`` is a local folder, uploaded file by file with the manifest last.

    ``seal(files)`` hands finished files, names of files in ``tmp`` or (name, bytes) to be written there, to a
    thread that writes and hashes them (:func:`seal_files`) while ``fill`` goes on rendering, and returns the
    Future of that (done once they are written: then their bytes may be reused); files ``fill`` never hands
    over (shard-level files) are sealed at the end. Every file is fsynced before the manifest is written, all
    at the shard's end (:func:`sync_files`) rather than one by one as they are written: the disk's journal
    commits and cache flushes come once per shard instead of once per file, and with two workers the per-file
    fsyncs queued behind each other's and left a core waiting on I/O (``bench/bench_pipeline.py`` prints
    the machine's iowait during the two-worker runs).

    ``rendered()``, if given, is called once ``fill`` has returned, before the shard's end: from there on the
    shard only waits for its last files to be written, hashed and fsynced, so a pool task uses it to give its
    worker thread to the next shard (:func:`worldgen.jobs.shard_task`).
    """
    final = out / SHARDS_DIR / shard_id
    existing = load_manifest(final)
    if existing is not None:
        return existing
    tmp = scratch_folder(final, uuid.uuid4().hex[:8])
    try:
        sealed = []
        with ThreadPoolExecutor(1, thread_name_prefix="worldgen-seal") as sealer:

            def seal(names: list) -> Future:
                sealed.append(sealer.submit(seal_files, tmp, names, False))
                return sealed[-1]

            samples = fill(tmp, seal)
            if rendered is not None:
                rendered()
            files = {name: entry for fut in sealed for name, entry in fut.result().items()}
        sync_files(tmp, list(files))
        files.update(seal_files(tmp, sorted(p.name for p in tmp.iterdir() if p.name not in files)))
        manifest = seal_json(
            {
                "format_version": SHARD_VERSION,
                "shard": shard_id,
                "scenes": scenes,
                "spec_sha256": spec_sha256,
                "samples": samples,
                "files": files,
            }
        )
        write_json(tmp / MANIFEST_FILE, manifest)
        if isinstance(final, RemotePath):
            upload_folder(tmp, final, MANIFEST_FILE)
        else:
            publish(tmp, final)
        return manifest
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def index_shard(out: Location, shard: int, manifest: dict) -> None:
    """Add a shard published on its own (an episode of the closed loop or of the interactive environment) to the
    dataset's index, so that opening the folder reads no manifest: the index is rewritten as one segment with the
    shard's rows, unless it lists the shard already (a rerun). The render driver batches its shards instead
    (:class:`worldgen.index.IndexWriter`); an index that misses a shard only costs that shard's manifest read."""
    meta = load_dataset_json(out)
    if shard not in load_index(out, meta).shards:
        merge(out, meta, [manifest_rows(shard, manifest, [c["name"] for c in meta["cameras"]])])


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
