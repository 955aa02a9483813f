"""Exporters: a finished WorldGen dataset rewritten in layouts the field's training code already reads.

Every exporter reads the dataset only through the loader (:mod:`worldgen.data`, checksums verified)
and writes into a private folder next to ``out`` that is renamed into place when complete, so an
interrupted export leaves nothing that looks finished. Layouts and precision: docs/FORMAT.md "Exporting".
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

from ..format import FormatError
from ..storage import location
from . import coco, kitti, sintel, wds

EXPORTERS = {"sintel": sintel.export, "kitti": kitti.export, "coco": coco.export, "webdataset": wds.export}


def export_dataset(
    root: str | Path, fmt: str, out: str | Path, cameras: list[str] | None = None, progress: bool = False
) -> int:
    """Write the dataset at ``root`` (a folder or an fsspec URL) as ``fmt`` into the new local folder ``out``;
    returns the number of items written."""
    if fmt not in EXPORTERS:
        raise ValueError(f"unknown export format {fmt!r} (choose from {', '.join(EXPORTERS)})")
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
