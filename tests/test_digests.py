"""Shard manifests' file digests: v3 writes blake3, v1/v2 shards (sha256) still read and verify, and a
manifest this WorldGen cannot read is refused in one line naming it."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from worldgen import writer
from worldgen.cli.main import main
from worldgen.data import WorldGenDataset
from worldgen.format import (
    MANIFEST_FILE,
    SHARDS_DIR,
    FormatError,
    digest_bytes,
    load_manifest,
    seal_json,
    shard_name,
    verify_shard,
    write_json,
)
from worldgen.spec import load_spec
from worldgen.testing import TINY_PILE, render_spec
from worldgen.writer import seal_files

TWO_SHARDS = ["dataset.scenes=2", "dataset.scenes_per_shard=1", "dataset.frames=2"]


@pytest.fixture
def dataset(tmp_path):
    return render_spec(tmp_path, TINY_PILE, TWO_SHARDS, index=False)


def rewrite(shard, **changes) -> None:
    manifest = {k: v for k, v in load_manifest(shard).items() if k != "checksum"}
    write_json(shard / MANIFEST_FILE, seal_json({**manifest, **changes}))


def as_v2(shard) -> None:
    """The manifest a v2 writer would have sealed for the same files: sha256 digests."""
    files = {n: {"sha256": hashlib.sha256((shard / n).read_bytes()).hexdigest(), "bytes": e["bytes"]}
             for n, e in load_manifest(shard)["files"].items()}  # fmt: skip
    rewrite(shard, format_version=2, files=files)


def test_v3_manifests_record_the_blake3_of_every_file(dataset):
    for shard in sorted((dataset / SHARDS_DIR).iterdir()):
        manifest = load_manifest(shard)
        assert manifest["format_version"] == 3
        for name, entry in manifest["files"].items():
            data = (shard / name).read_bytes()
            assert entry == {"blake3": digest_bytes(data, "blake3"), "bytes": len(data)}


def test_a_v2_shard_with_sha256_digests_reads_and_verifies_beside_v3_ones(dataset):
    v2 = dataset / SHARDS_DIR / "000000"
    as_v2(v2)
    modalities = ["rgb", "depth", "flow_fw_valid"]
    assert len(WorldGenDataset(dataset, modalities)) == 4
    for sample in WorldGenDataset(dataset, modalities):
        assert sample["depth"].shape[-2:] == sample["rgb"].shape[-2:]
    assert verify_shard(v2) == [] and main(["inspect", str(dataset), "--verify"]) == 0
    assert_a_flipped_bit_is_caught(dataset, v2, "depth", lambda n: n - 1, 1)  # one bit: only the sha256 sees it


def test_a_flipped_bit_in_a_v3_file_is_caught(dataset):
    shard = dataset / SHARDS_DIR / "000001"
    assert_a_flipped_bit_is_caught(dataset, shard, "rgb", lambda n: n // 2, 4)


def assert_a_flipped_bit_is_caught(dataset, shard, modality: str, offset, bit: int) -> None:
    """Flip ``bit`` at byte ``offset(size)`` of the shard's first ``modality`` EXR (same size): the shard check
    and the loader must both name it as a checksum mismatch."""
    victim = next(n for n in sorted(load_manifest(shard)["files"]) if n.endswith(f".{modality}.exr"))
    data = bytearray((shard / victim).read_bytes())
    data[offset(len(data))] ^= bit
    (shard / victim).write_bytes(bytes(data))
    assert verify_shard(shard) == [f"{shard / victim}: checksum mismatch"]
    with pytest.raises(FormatError, match="checksum mismatch"):
        [s[modality] for s in WorldGenDataset(dataset, [modality])]


def test_a_manifest_of_a_newer_worldgen_or_without_digests_is_refused_naming_it(dataset):
    shard = dataset / SHARDS_DIR / "000000"
    files = {n: {"bytes": e["bytes"], "md5": "0" * 32} for n, e in load_manifest(shard)["files"].items()}
    rewrite(shard, format_version=4)
    with pytest.raises(FormatError, match=r"manifest.json: shard format_version 4 is not one this WorldGen reads"):
        load_manifest(shard)
    write_json(shard / MANIFEST_FILE, seal_json({**load_manifest(dataset / SHARDS_DIR / "000001"), "files": files}))
    with pytest.raises(FormatError, match=r"manifest.json: files entry '.*' has no bytes and digest"):
        load_manifest(shard)


def test_sealing_writes_handed_over_bytes_and_hashes_them_like_a_file_read_back(tmp_path):
    blob, array = b"worldgen" * 1000, np.arange(70000, dtype=np.uint8)
    (tmp_path / "c.bin").write_bytes(b"on disk already")
    entries = seal_files(tmp_path, [("a.bin", blob), ("b.exr", array), "c.bin"])
    assert (tmp_path / "a.bin").read_bytes() == blob and (tmp_path / "b.exr").read_bytes() == array.tobytes()
    assert entries == seal_files(tmp_path, ["a.bin", "b.exr", "c.bin"])  # the same as reading them back
    assert entries["b.exr"] == {"blake3": digest_bytes(array.tobytes()), "bytes": 70000}


def test_every_file_of_a_shard_is_fsynced_before_its_manifest_is_written(tiny_spec_path, tmp_path, monkeypatch):
    """The per-frame seals write without fsync; the shard's end fsyncs them all, and only then the manifest."""
    spec = load_spec(tiny_spec_path, ['outputs.compression="none"'])
    events, real_fsync, real_write_json = [], os.fsync, writer.write_json

    def spy_fsync(fd):
        events.append(("fsync", os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))))
        return real_fsync(fd)

    def spy_write_json(path, data):
        events.append(("json", Path(path).name))
        return real_write_json(path, data)

    monkeypatch.setattr(os, "fsync", spy_fsync)
    monkeypatch.setattr(writer, "write_json", spy_write_json)
    out = tmp_path / "out"
    writer.prepare(out, writer.dataset_metadata(spec))
    events.clear()
    writer.write_shard(spec, 0, out)
    manifest_at = events.index(("json", MANIFEST_FILE))
    synced = {name for kind, name in events[:manifest_at] if kind == "fsync"}
    files = {p.name for p in (out / SHARDS_DIR / shard_name(0)).iterdir()} - {MANIFEST_FILE}
    assert len(files) > 2 and files <= synced
