"""Exporters: a finished WorldGen dataset rewritten in layouts the field's training code already reads.

Every exporter reads the dataset only through the loader (:mod:`worldgen.data`, checksums verified)
and writes into a private folder next to ``out`` that is renamed into place when complete, so an
interrupted export leaves nothing that looks finished. On an object store (``out`` an fsspec URL), which
has no renames, the export is written to a local temp folder, uploaded file by file, and ``_SUCCESS``
is uploaded last (Hadoop's convention): the export is complete exactly when that object exists.
Layouts and precision: docs/FORMAT.md "Exporting".
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import uuid
from pathlib import Path

from ..format import FormatError
from ..storage import RemotePath, location, upload_tree
from . import coco, kitti, sintel, wds

EXPORTERS = {"sintel": sintel.export, "kitti": kitti.export, "coco": coco.export, "webdataset": wds.export}
DONE_MARKER = "_SUCCESS"  # uploaded last when exporting to an object store


def export_dataset(
    root: str | Path, fmt: str, out: str | Path, cameras: list[str] | None = None, progress: bool = False
) -> int:
    """Write the dataset at ``root`` (a folder or an fsspec URL) as ``fmt`` into ``out``, a new local folder
    or an empty prefix of an object store; returns the number of items written."""
    if fmt not in EXPORTERS:
        raise ValueError(f"unknown export format {fmt!r} (choose from {', '.join(EXPORTERS)})")
    dest = location(out)
    if isinstance(dest, RemotePath):
        return _export_to_store(root, fmt, dest, cameras, progress)
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"{out}: exists and is not an empty folder; choose a new --out")
    if not out.parent.is_dir():
        raise FormatError(f"{out.parent}: no such folder")
    tmp = out.parent / f".{out.name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        count = EXPORTERS[fmt](location(root), tmp, cameras=cameras, progress=progress)
        if out.exists():
            out.rmdir()  # empty (checked above)
        os.rename(tmp, out)
        return count
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _export_to_store(root, fmt: str, dest: RemotePath, cameras, progress: bool) -> int:
    """Export into a local temp folder, then upload it with :data:`DONE_MARKER` last (no renames on a store).

    Needs local disk space for the whole export while it uploads."""
    if next(iter(dest.iterdir()), None) is not None:
        raise FileExistsError(f"{dest}: holds objects already; choose a new --out")
    tmp = Path(tempfile.mkdtemp(prefix="worldgen-export-"))
    try:
        count = EXPORTERS[fmt](location(root), tmp, cameras=cameras, progress=progress)
        files = sum(1 for p in tmp.rglob("*") if p.is_file())
        marker = json.dumps({"format": fmt, "items": count, "files": files}, sort_keys=True) + "\n"
        upload_tree(tmp, dest, DONE_MARKER, marker.encode())
        return count
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
