"""Where a dataset lives: a local folder, or any fsspec URL (``s3://bucket/prefix``, ``gs://``, ``memory://``).

:func:`location` turns ``--out``/``DIR`` into a path object: a :class:`pathlib.Path` for a local folder
(so local datasets are written exactly as before, byte for byte) or a :class:`RemotePath`, the part of
the pathlib API the format code uses (``/``, ``name``, ``read_bytes``, ``is_file``, ``iterdir``, ``stat``,
``open``), over an fsspec filesystem. Readers (format.py, data.py, inspect, export) take either.

Publishing differs, and only here: a local shard folder is renamed into place (atomic), while an
object store has no renames, so :func:`upload_folder` uploads every file first and ``manifest.json``
last; a shard prefix without a manifest is debris that readers and resume treat as absent.
Credentials and endpoints come from fsspec's own configuration (``FSSPEC_S3_ENDPOINT_URL``,
``FSSPEC_S3_KEY``..., ``~/.config/fsspec/*.json``) or the backend's environment (``AWS_ENDPOINT_URL``,
``AWS_ACCESS_KEY_ID``, ``AWS_DEFAULT_REGION``; docs/FORMAT.md "Object storage").
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


def is_url(where) -> bool:
    """``where`` names an fsspec URL (``file://`` counts as local)."""
    return isinstance(where, RemotePath) or (
        isinstance(where, str) and bool(_URL.match(where)) and not where.startswith("file://")
    )


def location(where: str | os.PathLike | RemotePath) -> Path | RemotePath:
    """The dataset root ``where`` as a path object: Path for local folders, RemotePath for URLs."""
    if isinstance(where, (Path, RemotePath)):
        return where
    if is_url(where):
        import fsspec

        fs, path = fsspec.core.url_to_fs(where)
        return RemotePath(fs, path.rstrip("/"), where.split("://", 1)[0])
    return Path(where[len("file://") :] if str(where).startswith("file://") else where)


class _Stat:
    def __init__(self, size: int):
        self.st_size = size


class RemotePath:
    """A file or prefix on an fsspec filesystem, with the pathlib methods the format code calls.

    Listings are never cached: another process (a Dask worker) may have published a shard since.
    """

    def __init__(self, fs, path: str, protocol: str):
        self.fs, self.path, self.protocol = fs, path, protocol

    def __truediv__(self, part: str) -> RemotePath:
        return RemotePath(self.fs, f"{self.path}/{part}", self.protocol)

    def __str__(self) -> str:
        return f"{self.protocol}://{self.path}"

    def __repr__(self) -> str:
        return f"RemotePath({str(self)!r})"

    def __eq__(self, other) -> bool:
        return isinstance(other, RemotePath) and str(other) == str(self)

    def __hash__(self) -> int:
        return hash(str(self))

    @property
    def name(self) -> str:
        return self.path.rsplit("/", 1)[-1]

    @property
    def parent(self) -> RemotePath:
        return RemotePath(self.fs, self.path.rsplit("/", 1)[0], self.protocol)

    def read_bytes(self) -> bytes:
        return self.fs.cat_file(self.path)

    def write_bytes(self, data: bytes) -> None:
        """One PUT: an object store shows the whole object or nothing, so no temp name is needed."""
        self.fs.pipe_file(self.path, data)

    def open(self, mode: str = "rb"):
        return self.fs.open(self.path, mode)

    def exists(self) -> bool:
        self.fs.invalidate_cache(self.path)
        return self.fs.exists(self.path)

    def is_file(self) -> bool:
        self.fs.invalidate_cache(self.path)
        return self.fs.isfile(self.path)

    def is_dir(self) -> bool:
        self.fs.invalidate_cache(self.path)
        return self.fs.isdir(self.path)

    def stat(self) -> _Stat:
        return _Stat(int(self.fs.size(self.path)))

    def iterdir(self):
        self.fs.invalidate_cache(self.path)
        try:
            names = self.fs.ls(self.path, detail=False)
        except FileNotFoundError:
            return iter(())
        return iter(
            sorted(RemotePath(self.fs, n.rstrip("/"), self.protocol) for n in names if n.rstrip("/") != self.path)
        )

    def mkdir(self, parents: bool = False, exist_ok: bool = False) -> None:
        """Object stores have no folders; creates the bucket where the root names a missing one."""
        self.fs.makedirs(self.path, exist_ok=True)

    def rmtree(self) -> None:
        self.fs.invalidate_cache(self.path)
        if self.fs.exists(self.path):
            self.fs.rm(self.path, recursive=True)

    def __lt__(self, other: RemotePath) -> bool:
        return self.path < other.path


Location = Path | RemotePath  # what location() returns: a local folder or a folder on a store


def scratch_folder(final: Path | RemotePath, token: str) -> Path:
    """A private local folder to write a shard into before it is published: ``.tmp-<id>-<token>``
    beside ``final`` for a local dataset (renamed into place later), a local temp folder for a remote one."""
    if isinstance(final, RemotePath):
        return Path(tempfile.mkdtemp(prefix=f"worldgen-{final.name}-{token}-"))
    tmp = final.parent / f".tmp-{final.name}-{token}"
    tmp.mkdir(parents=True)
    return tmp


def upload_folder(tmp: Path, final: RemotePath, manifest: str) -> None:
    """Publish the sealed local folder ``tmp`` (``manifest`` written in it) as the remote shard ``final``:
    every file is uploaded, the manifest last, so the shard exists exactly when its manifest does; then
    ``tmp`` is removed. (A local shard is published by one rename instead: writer.publish.)"""
    names = sorted(p.name for p in tmp.iterdir() if p.name != manifest)
    final.fs.put([str(tmp / n) for n in names], [f"{final.path}/{n}" for n in names])
    final.fs.put_file(str(tmp / manifest), f"{final.path}/{manifest}")
    shutil.rmtree(tmp, ignore_errors=True)


def upload_tree(tmp: Path, final: RemotePath, marker: str, marker_bytes: bytes) -> None:
    """Upload every file under the local folder ``tmp`` to the prefix ``final`` (same relative paths), then
    ``marker`` last: on a store, a tree written this way is complete exactly when its marker exists."""
    files = sorted(p for p in tmp.rglob("*") if p.is_file())
    rel = [p.relative_to(tmp).as_posix() for p in files]
    if files:
        final.fs.put([str(p) for p in files], [f"{final.path}/{r}" for r in rel])
    final.fs.pipe_file(f"{final.path}/{marker}", marker_bytes)


def remove_tree(path: Path | RemotePath) -> None:
    """Remove a folder (local) or every object under a prefix (remote); missing is fine."""
    if isinstance(path, RemotePath):
        path.rmtree()
    else:
        shutil.rmtree(path, ignore_errors=True)
