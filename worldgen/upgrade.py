"""``worldgen upgrade DIR``: rewrite a v1 or v2 dataset as format v3, in place, resumably and verifiably.

v2 -> v3 changed dataset.json only (the shard plan described, not listed): a v2 dataset gets a
resealed v3 dataset.json of the same spec (its codec kept) and nothing else changes. Shard manifests
of version 3 record blake3 digests where v2 recorded sha256, in the same layout: v2 shards are read
as they are and left alone. A v1 dataset's shards are rewritten as follows.

Nothing changes until every v1 shard has passed its checksums. Each shard is then rewritten into
a private ``shards/.tmp-<id>-<token>`` folder (the writer's own ``write_frame`` and sealing), every
array is read back from the new files and compared bit for bit with the v1 arrays, and only then
is the shard swapped in: ``<id>`` -> ``.upgrade-<id>-old``, tmp -> ``<id>``, the old folder removed.
A crash at any point leaves each shard v1 or v2 (a rerun puts a half-swapped shard back first),
readers take either, and a rerun continues with the shards still at v1 (with the same codec,
recorded in ``.worldgen-upgrade.json`` until the upgrade finishes). ``dataset.json`` is rewritten
last, once every shard has the v2 layout, as a v3 render of the same spec would write it.
"""

from __future__ import annotations

import json
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import index, writer
from .format import (
    DATASET_FILE,
    FORMAT_VERSION,
    MANIFEST_FILE,
    MODALITIES,
    SHARD_VERSION,
    SHARDS_DIR,
    FormatError,
    decode_exr,
    exr_name,
    load_dataset_json,
    load_manifest,
    plan_of,
    read_exr,
    read_npz,
    sample_stem,
    seal_json,
    verify_shard,
    write_frame,
    write_json,
)
from .jobs import output_lock
from .spec import Spec

PROGRESS_FILE = ".worldgen-upgrade.json"


@dataclass
class UpgradeReport:
    upgraded: list[str] = field(default_factory=list)
    already: list[str] = field(default_factory=list)
    unfinished: list[str] = field(default_factory=list)


def read_v1_sample(shard_dir: Path, stem: str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(modality arrays, metadata) of one v1 sample, exactly as stored."""
    npz = read_npz((shard_dir / f"{stem}.npz").read_bytes())
    arrays = {k: v for k, v in npz.items() if k in MODALITIES}
    meta = {k: v for k, v in npz.items() if k not in MODALITIES}
    exr_path = shard_dir / f"{stem}.exr"
    if exr_path.exists():
        channels = read_exr(exr_path)
        held = [
            m.name
            for m in MODALITIES.values()
            if m.file == "exr" and m.exr_channels(1) and all(c in channels for c in m.exr_channels(1))
        ]
        arrays.update(decode_exr(channels, held, 1))
    return arrays, meta


def upgrade_dataset(root: str | Path, compression: str | None = None) -> UpgradeReport:
    """Rewrite every finished v1 shard of ``root`` with EXR ``compression`` (default none) and dataset.json as v3;
    see the module docstring. A v2 or v3 dataset keeps the codec it was rendered with (its spec_sha256 too)."""
    root = Path(root)
    meta = load_dataset_json(root)
    shards = root / SHARDS_DIR
    if meta["format_version"] >= 2:
        kept = meta["spec"].get("outputs", {}).get("compression", "none")
        if compression not in (None, kept):
            raise FormatError(
                f"{root / DATASET_FILE}: a v{meta['format_version']} dataset keeps its EXR codec "
                f"({kept}); --compression applies to v1 shards only"
            )
        compression = kept
    compression = compression or "none"
    try:
        spec = Spec.model_validate(
            {**meta["spec"], "outputs": {**meta["spec"].get("outputs", {}), "compression": compression}}
        )
    except ValueError as e:
        first = str(e).splitlines()
        raise FormatError(
            f"{root / DATASET_FILE}: its spec does not validate any more, cannot upgrade: {' '.join(first[:3])}"
        ) from None
    new_meta = writer.dataset_metadata(spec)
    if plan_of(new_meta) != plan_of(meta):
        raise FormatError(f"{root / DATASET_FILE}: its shard plan differs from the spec's; cannot upgrade")
    report = UpgradeReport()
    with output_lock(root):
        _recover(shards)
        todo = []
        for sid in plan_of(meta).ids():
            manifest = load_manifest(shards / sid)
            if manifest is None:
                report.unfinished.append(sid)
            elif manifest.get("format_version", 1) >= 2:
                report.already.append(sid)
            else:
                todo.append(sid)
        problems = [p for sid in todo for p in verify_shard(shards / sid)]
        if problems:
            raise FormatError(
                f"{problems[0]}; upgrade refused, nothing changed ({len(problems)} bad files: "
                f"worldgen inspect {root} --verify)"
            )
        _claim(root, compression)
        for sid in todo:
            _upgrade_shard(shards / sid, compression, new_meta["spec_sha256"])
            report.upgraded.append(sid)
        sealed = seal_json(new_meta)
        if meta != sealed:
            write_json(root / DATASET_FILE, sealed)
        if todo or meta["format_version"] == 1:  # v2 -> v3 changes no manifest: its index stays valid
            index.rebuild(root, new_meta)  # the shard index a render leaves (every manifest changed)
        (root / PROGRESS_FILE).unlink(missing_ok=True)
    return report


def _claim(root: Path, compression: str) -> None:
    """Record the codec of an upgrade in progress, so that a resumed one cannot mix codecs."""
    path = root / PROGRESS_FILE
    if path.exists():
        started = json.loads(path.read_text()).get("compression")
        if started != compression:
            raise FormatError(
                f"{path}: an upgrade with --compression {started} is in progress; rerun it with --compression {started}"
            )
    else:
        write_json(path, {"compression": compression})


def _recover(shards: Path) -> None:
    """Finish or undo a swap a crash interrupted, and drop unfinished temp folders."""
    for old in shards.glob(".upgrade-*-old"):
        final = shards / old.name[len(".upgrade-") : -len("-old")]
        if load_manifest(final) is not None:
            shutil.rmtree(old)
        else:
            if final.exists():
                shutil.rmtree(final)
            old.rename(final)
    for debris in shards.glob(".tmp-*"):
        shutil.rmtree(debris, ignore_errors=True)


def _upgrade_shard(shard_dir: Path, compression: str, spec_sha256: str) -> None:
    manifest = load_manifest(shard_dir)
    tmp = shard_dir.with_name(f".tmp-{shard_dir.name}-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    try:
        samples = []
        for s in manifest["samples"]:
            stem = sample_stem(s["scene"], s["camera"], s["frame"])
            arrays, meta = read_v1_sample(shard_dir, stem)
            names = write_frame(tmp, stem, arrays, meta, compression)
            again, again_meta = _read_v2_sample(tmp, stem, arrays)
            if not _identical(arrays, again) or not _identical(meta, again_meta):
                raise FormatError(
                    f"{shard_dir / stem}: the v2 files do not read back as the v1 arrays; "
                    f"upgrade stopped, shard {shard_dir.name} left at v1"
                )
            samples.append(writer.sample_entry(meta, names))
        new = seal_json(
            {
                "format_version": SHARD_VERSION,
                "shard": manifest["shard"],
                "scenes": manifest["scenes"],
                "spec_sha256": spec_sha256,
                "samples": samples,
                "files": writer.seal_files(tmp, [n for s in samples for n in s["files"]]),
            }
        )
        write_json(tmp / MANIFEST_FILE, new)
        old = shard_dir.with_name(f".upgrade-{shard_dir.name}-old")
        shard_dir.rename(old)
        writer.publish(tmp, shard_dir)
        shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _read_v2_sample(folder: Path, stem: str, like: dict) -> tuple[dict, dict]:
    npz = read_npz((folder / f"{stem}.npz").read_bytes())
    arrays = {k: npz[k] for k in like if MODALITIES[k].file == "npz"}
    for k in like:
        if MODALITIES[k].file == "exr":
            arrays.update(decode_exr(read_exr(folder / exr_name(stem, k)), [k]))
    return arrays, {k: v for k, v in npz.items() if k not in MODALITIES}


def _identical(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        a[k].dtype == b[k].dtype
        and a[k].shape == b[k].shape
        and np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
        for k in a
    )


def describe(report: UpgradeReport, root: Path) -> str:
    return (
        f"{root}: format v{FORMAT_VERSION}: {len(report.upgraded)} shards upgraded to the v{SHARD_VERSION} layout, "
        f"{len(report.already)} already in the per-modality layout (v2 or later)"
        + (f", {len(report.unfinished)} unfinished (render finishes them)" if report.unfinished else "")
    )
