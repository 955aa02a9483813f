"""The shard index: the loader and inspect open a dataset without a manifest per shard; the manifests stay the truth."""

from __future__ import annotations

import re
import shutil
import tomllib

import numpy as np
import pytest
import torch
from conftest import TINY, render_in_process, tree_bytes

import worldgen.data
import worldgen.format
from worldgen import index as wi
from worldgen.cli.main import main
from worldgen.data import WorldGenDataset, WorldGenStream
from worldgen.format import DATASET_FILE, SHARDS_DIR, load_dataset_json, load_manifest, plan_of, seal_json, write_json
from worldgen.spec import validate_data


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    data = tomllib.loads(TINY)
    data["dataset"].update(scenes=3, frames=2)
    return render_in_process(validate_data(data, "tiny.toml"), tmp_path_factory.mktemp("index") / "ds")


@pytest.fixture
def ds(reference, tmp_path):
    return shutil.copytree(reference, tmp_path / "ds")


@pytest.fixture
def manifest_reads(monkeypatch):
    """Counts manifest reads by the loader and by inspect."""
    calls = []
    real = worldgen.format.load_manifest

    def counting(shard_dir):
        calls.append(shard_dir)
        return real(shard_dir)

    monkeypatch.setattr(worldgen.data, "load_manifest", counting)
    monkeypatch.setattr(worldgen.format, "load_manifest", counting)
    return calls


def every_sample(root, **kw):
    ds = WorldGenDataset(root, ["depth"], **kw)
    return [ds[i] for i in range(len(ds))]


def assert_same(a, b):
    assert len(a) == len(b) > 0
    for x, y in zip(a, b):
        assert all(torch.equal(x[k], y[k]) for k in x)


def segment_files(root):
    return sorted((root / wi.INDEX_DIR).glob("segment-*.npy"))


def test_opening_reads_no_manifest(ds, manifest_reads, capsys):
    assert len(segment_files(ds)) == 1
    loader = WorldGenDataset(ds, ["depth"])
    assert len(loader) == 6 and manifest_reads == []
    assert int(loader[3]["scene"]) == 1 and len(manifest_reads) == 1  # the shard's manifest, on first read
    assert sorted(WorldGenStream(ds, ["depth"]).reader.shards) == ["000000", "000001", "000002"]
    manifest_reads.clear()
    assert main(["inspect", str(ds)]) == 0
    assert "shards: 3/3 finished, 6 samples" in capsys.readouterr().out and manifest_reads == []


def test_without_an_index_every_manifest_is_read_and_the_result_is_the_same(ds, reference, manifest_reads, capsys):
    shutil.rmtree(ds / wi.INDEX_DIR)
    loader = WorldGenDataset(ds, ["depth"])
    assert len(manifest_reads) == 3
    assert_same([loader[i] for i in range(len(loader))], every_sample(reference))
    assert main(["inspect", str(ds)]) == 0
    assert "shards: 3/3 finished, 6 samples" in capsys.readouterr().out
    assert main(["inspect", str(ds), "--reindex"]) == 0
    assert tree_bytes(ds) == tree_bytes(reference)  # the rebuilt index is the one the render wrote


def test_a_damaged_segment_is_ignored(ds, reference, manifest_reads):
    (seg,) = segment_files(ds)
    data = bytearray(seg.read_bytes())
    data[-3] ^= 0xFF
    seg.write_bytes(bytes(data))
    assert len(wi.load_index(ds, load_dataset_json(ds)).shards) == 0
    assert_same(every_sample(ds), every_sample(reference))


def _rows(root, meta, shards):
    names = [c["name"] for c in meta["cameras"]]
    return wi.Index.concat([wi.manifest_rows(k, load_manifest(root / SHARDS_DIR / f"{k:06d}"), names) for k in shards])


def test_a_stale_row_is_never_trusted_over_the_manifest(ds, capsys):
    meta = load_dataset_json(ds)
    good = _rows(ds, meta, [0, 1, 2])
    stale = wi.Index(good.shards, good.digests.copy(), good.counts, good.scenes, good.cameras, good.frames.copy())
    stale.digests[1] ^= np.uint64(1)  # shard 1 "changed since it was indexed", and its rows disagree with its manifest
    stale.frames[2:4] = stale.frames[2:4][::-1]
    shutil.rmtree(ds / wi.INDEX_DIR)
    wi.write_segment(ds, stale)
    loader = WorldGenDataset(ds, ["depth"])
    assert int(loader[0]["scene"]) == 0  # shard 0's row is right
    with pytest.raises(wi.StaleIndex, match="stale: shard 000001"):
        loader[2]
    capsys.readouterr()
    assert main(["inspect", str(ds), "--verify"]) == 1
    assert "stale for 000001" in capsys.readouterr().out
    assert main(["inspect", str(ds), "--reindex", "--verify"]) == 0
    assert len(every_sample(ds)) == 6


def test_overlapping_segments_merge_and_a_conflict_falls_back_to_the_manifest(ds, manifest_reads):
    meta = load_dataset_json(ds)
    shutil.rmtree(ds / wi.INDEX_DIR)
    wi.write_segment(ds, _rows(ds, meta, [0, 1]))
    wi.write_segment(ds, _rows(ds, meta, [1, 2]))
    assert wi.load_index(ds, meta).shards.tolist() == [0, 1, 2]
    other = _rows(ds, meta, [2])
    other.digests[0] ^= np.uint64(1)
    wi.write_segment(ds, other)  # two rows of shard 2 that disagree: neither is used
    assert wi.load_index(ds, meta).shards.tolist() == [0, 1]
    manifest_reads.clear()
    assert len(WorldGenDataset(ds, ["depth"])) == 6 and len(manifest_reads) == 1


def test_writer_segments_merge_into_the_index_a_rebuild_writes(ds, reference, monkeypatch):
    """Segments as shards finish (one per shard here), merged at the end; shards a killed run never indexed
    (shard 2: finished, but its row lost) are read from their manifests."""
    meta = load_dataset_json(ds)
    shutil.rmtree(ds / wi.INDEX_DIR)
    monkeypatch.setattr(wi, "FLUSH_EVERY", 1)
    w = wi.IndexWriter(ds, meta)
    for k in (1, 0):
        w.add(k, load_manifest(ds / SHARDS_DIR / f"{k:06d}"))
    assert len(segment_files(ds)) == 2
    w.finish([0, 1, 2])
    assert tree_bytes(ds) == tree_bytes(reference)


def test_rows_outside_the_plan_are_not_this_datasets_index(ds, manifest_reads):
    meta = load_dataset_json(ds)
    rows = _rows(ds, meta, [0, 1, 2])
    shutil.rmtree(ds / wi.INDEX_DIR)
    wi.write_segment(ds, wi.Index(rows.shards + 5, rows.digests, rows.counts, rows.scenes, rows.cameras, rows.frames))
    assert len(wi.load_index(ds, meta).shards) == 0
    manifest_reads.clear()
    assert len(WorldGenDataset(ds, ["depth"])) == 6 and len(manifest_reads) == 3


def test_a_shard_without_samples_keeps_its_row():
    rows = wi.Index(
        np.array([0, 1, 2]),
        np.array([7, 8, 9], np.uint64),
        np.array([2, 0, 1]),
        np.array([0, 0, 2]),
        np.array([0, 1, 0], np.int16),
        np.array([0, 1, 0]),
    )
    back = wi._parse_segment(wi.segment_bytes(rows))
    for name in ("shards", "digests", "counts", "scenes", "cameras", "frames"):
        assert np.array_equal(getattr(back, name), getattr(rows, name)), name


def test_pairs_from_rows_match_pairs_from_manifests(ds):
    """The vectorised pairing over index rows gives the pairs the per-shard (manifest) pairing gives."""
    loader = WorldGenDataset(ds, ["depth"], pairs=True, offset=1)
    stream = WorldGenStream(ds, ["depth"], pairs=True, offset=1, shuffle=False)
    got = [(a.scene, a.frame, b.frame) for a, b in loader.items]
    assert got == [(s, 0, 1) for s in range(3)]
    assert len(list(stream)) == 3
    back = WorldGenDataset(ds, ["depth"], pairs=True, offset=-1)
    assert [(a.scene, a.frame, b.frame) for a, b in back.items] == [(s, 1, 0) for s in range(3)]
    assert np.all([torch.equal(back[i]["frame1"]["depth"], loader[i]["frame0"]["depth"]) for i in range(3)])


def test_dataset_json_describes_the_regular_plan(reference):
    meta = load_dataset_json(reference)
    assert "shards" not in meta and meta["shard_plan"] == {"shards": 3, "scenes": 3, "scenes_per_shard": 1}
    plan = plan_of(meta)
    assert list(plan.entries()) == [{"id": f"{k:06d}", "scenes": [k], "samples": 2} for k in range(3)]
    big = plan_of({**meta, "shard_plan": {"shards": 334, "scenes": 1000, "scenes_per_shard": 3}})
    assert big.scenes(333) == [999] and big.scenes(332) == [996, 997, 998] and big.samples(333) == 2
    assert big.holds(np.array([0, 333])) and not big.holds(np.array([0, 334]))
    assert big.missing(np.arange(1, 334)).tolist() == [0]


def relist(root, ids):
    """``root``'s dataset.json as a v3 listed plan of the shards ``ids`` only (as one shard per episode writes)."""
    meta = load_dataset_json(root)
    listed = [e for e in plan_of(meta).entries() if e["id"] in ids]
    body = {k: v for k, v in meta.items() if k not in ("shard_plan", "checksum")}
    write_json(root / DATASET_FILE, seal_json({**body, "shards": [{**e, "samples": None} for e in listed[::-1]]}))


def test_a_listed_plan_with_gaps_reads_shards_by_number(ds, reference, manifest_reads, capsys):
    """Non-contiguous shard ids (episode seeds 0 and 2): index rows and the loader use the shard number."""
    every = every_sample(reference)
    shutil.rmtree(ds / SHARDS_DIR / "000001")
    shutil.rmtree(ds / wi.INDEX_DIR)
    relist(ds, {"000000", "000002"})
    got = every_sample(ds)
    assert [int(s["scene"]) for s in got] == [0, 0, 2, 2]
    assert_same(got, every[:2] + every[4:])
    assert main(["inspect", str(ds), "--reindex"]) == 0
    assert "shards: 2/2 finished, 4 samples" in capsys.readouterr().out
    assert wi.load_index(ds, load_dataset_json(ds)).shards.tolist() == [0, 2]
    manifest_reads.clear()
    assert_same(every_sample(ds), every[:2] + every[4:])
    assert len(manifest_reads) == 2  # one per shard, on first read: the index listed both


@pytest.mark.parametrize(
    "edit,needle",
    [
        (lambda m: m.update(shards=[{"id": "000000", "scenes": [0], "samples": 2}]), "exactly one of shard_plan"),
        (lambda m: m.pop("shard_plan"), "exactly one of shard_plan"),
        (lambda m: m["shard_plan"].update(shards=4), "shards = ceil(scenes / scenes_per_shard), got"),
        (lambda m: m["shard_plan"].update(scenes_per_shard=0), "shard_plan must be"),
    ],
)
def test_a_malformed_plan_is_one_line_naming_dataset_json(ds, capsys, edit, needle):
    meta = load_dataset_json(ds)
    body = {k: v for k, v in meta.items() if k != "checksum"}
    edit(body)
    write_json(ds / DATASET_FILE, seal_json(body))
    with pytest.raises(
        worldgen.format.FormatError, match=re.escape(f"{ds / DATASET_FILE}: ") + ".*" + re.escape(needle)
    ):
        WorldGenDataset(ds, ["depth"])
    assert main(["inspect", str(ds)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "dataset.json" in err and needle in err
