"""Format v1 datasets (tests/data/v1, written by the v1 writer) and v2 ones (a shard list in dataset.json): still
read, and `worldgen upgrade` to v3."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from conftest import TINY, render_in_process, tree_bytes

from worldgen import upgrade
from worldgen.cli.main import main
from worldgen.data import WorldGenDataset
from worldgen.format import DATASET_FILE, SHARDS_DIR, load_dataset_json, load_manifest, plan_of, seal_json, write_json
from worldgen.spec import validate_data

V1 = Path(__file__).parent / "data" / "v1"


@pytest.fixture(params=["pile", "sensors"])
def v1_copy(request, tmp_path) -> Path:
    out = tmp_path / request.param
    shutil.copytree(V1 / request.param, out)
    return out


def read_everything(root: Path) -> list[dict]:
    """Every sample of every camera with every modality it holds (and all metadata)."""
    meta = load_dataset_json(root)
    samples = []
    for cam in meta["cameras"]:
        names = [m["name"] for m in cam["modalities"]]
        ds = WorldGenDataset(
            root,
            names,
            cameras=[cam["name"]],
            metadata=(
                "scene",
                "frame",
                "timestamp",
                "K",
                "camera_to_world",
                "world_to_camera",
                "object_ids",
                "object_classes",
                "object_poses",
            ),
        )
        samples += [ds[i] for i in range(len(ds))]
    return samples


def same(a: list[dict], b: list[dict]) -> bool:
    return len(a) == len(b) and all(
        x.keys() == y.keys()
        and all(
            x[k].dtype == y[k].dtype and x[k].shape == y[k].shape and torch.equal(x[k].nan_to_num(), y[k].nan_to_num())
            for k in x
        )
        for x, y in zip(a, b)
    )


def test_v1_is_read_and_inspected(v1_copy, capsys):
    assert load_dataset_json(v1_copy)["format_version"] == 1
    samples = read_everything(v1_copy)
    assert samples and all(s["depth"].ndim == 3 for s in samples)
    assert main(["inspect", str(v1_copy), "--verify"]) == 0
    assert "format v1" in capsys.readouterr().out


def test_upgrade_keeps_every_array_and_verifies(v1_copy, capsys):
    before = read_everything(v1_copy)
    assert main(["upgrade", str(v1_copy)]) == 0
    meta = load_dataset_json(v1_copy)
    assert meta["format_version"] == 3 and "shards" not in meta
    assert len(plan_of(meta)) == len(load_dataset_json(V1 / v1_copy.name)["shards"])
    for sid in plan_of(meta).ids():
        manifest = load_manifest(v1_copy / SHARDS_DIR / sid)
        assert manifest["format_version"] == 3 and all("metadata" in s for s in manifest["samples"])
        assert all(set(e) == {"blake3", "bytes"} for e in manifest["files"].values())  # v3 digests
        assert not any(name.endswith("-0000.exr") for name in manifest["files"])  # no v1 sample EXR left
    assert same(before, read_everything(v1_copy))
    assert main(["inspect", str(v1_copy), "--verify"]) == 0
    done = tree_bytes(v1_copy)
    capsys.readouterr()
    assert main(["upgrade", str(v1_copy)]) == 0  # nothing left to do
    assert "0 shards upgraded" in capsys.readouterr().out and tree_bytes(v1_copy) == done


def test_interrupted_upgrade_resumes_to_the_same_bytes(tmp_path, monkeypatch):
    whole, broken = tmp_path / "whole", tmp_path / "broken"
    shutil.copytree(V1 / "pile", whole)
    shutil.copytree(V1 / "pile", broken)
    upgrade.upgrade_dataset(whole)

    from worldgen import writer

    calls, real_publish = [], writer.publish

    def crash_on_second_swap(tmp, final):
        calls.append(final)
        if len(calls) == 2:
            raise KeyboardInterrupt  # between the two renames of shard 000001
        real_publish(tmp, final)

    monkeypatch.setattr(writer, "publish", crash_on_second_swap)
    with pytest.raises(KeyboardInterrupt):
        upgrade.upgrade_dataset(broken)
    monkeypatch.undo()
    assert not (broken / SHARDS_DIR / "000001").exists()  # half-swapped: readers see it as unfinished
    assert load_manifest(broken / SHARDS_DIR / "000000")["format_version"] == 3
    assert len(WorldGenDataset(broken, ["depth"])) == 2  # the mixed dataset still reads
    report = upgrade.upgrade_dataset(broken)
    assert report.upgraded == ["000001"] and report.already == ["000000"]
    assert tree_bytes(broken) == tree_bytes(whole)


def test_corrupt_v1_shard_refused_nothing_changed(tmp_path, capsys):
    root = tmp_path / "pile"
    shutil.copytree(V1 / "pile", root)
    victim = root / SHARDS_DIR / "000001" / "000001-cam0-0000.exr"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    before = tree_bytes(root)
    assert main(["upgrade", str(root)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "000001-cam0-0000.exr: checksum mismatch; upgrade refused" in err
    assert tree_bytes(root) == before


def test_resume_needs_the_same_codec(tmp_path, capsys):
    root = tmp_path / "pile"
    shutil.copytree(V1 / "pile", root)
    (root / upgrade.PROGRESS_FILE).write_text(json.dumps({"compression": "zip"}))
    assert main(["upgrade", str(root)]) == 1
    assert "rerun it with --compression zip" in capsys.readouterr().err
    assert main(["upgrade", str(root), "--compression", "zip"]) == 0
    assert not (root / upgrade.PROGRESS_FILE).exists()
    assert load_dataset_json(root)["spec"]["outputs"]["compression"] == "zip"


@pytest.fixture(scope="module")
def v3_reference(tmp_path_factory):
    import tomllib

    data = tomllib.loads(TINY)
    data["dataset"].update(scenes=3, frames=2, scenes_per_shard=2)
    return render_in_process(validate_data(data, "tiny.toml"), tmp_path_factory.mktemp("v3") / "ds")


def as_v2(root: Path) -> Path:
    """``root``'s dataset.json as format v2 wrote it (every shard listed; shards and manifests are v2's)."""
    meta = load_dataset_json(root)
    plan = plan_of(meta)
    v2 = {k: v for k, v in meta.items() if k not in ("shard_plan", "checksum")}
    v2.update(format_version=2, shards=list(plan.entries()))
    write_json(root / DATASET_FILE, seal_json(v2))
    return root


def test_v2_upgrades_to_v3_changing_dataset_json_only(v3_reference, tmp_path, capsys):
    v2 = as_v2(shutil.copytree(v3_reference, tmp_path / "v2"))
    listed = load_dataset_json(v2)["shards"]
    assert [e["scenes"] for e in listed] == [[0, 1], [2]] and [e["samples"] for e in listed] == [4, 2]
    before, samples = tree_bytes(v2), read_everything(v2)
    assert main(["inspect", str(v2)]) == 0
    assert "format v2" in capsys.readouterr().out
    assert main(["upgrade", str(v2)]) == 0
    assert "0 shards upgraded" in capsys.readouterr().out
    after = tree_bytes(v2)
    assert after[DATASET_FILE] == tree_bytes(v3_reference)[DATASET_FILE]  # as a v3 render writes it
    assert {k: v for k, v in after.items() if k != DATASET_FILE} == {
        k: v for k, v in before.items() if k != DATASET_FILE
    }
    assert same(samples, read_everything(v2))
    assert main(["upgrade", str(v2)]) == 0 and tree_bytes(v2) == after  # nothing left to do


def test_v2_keeps_its_codec(v3_reference, tmp_path, capsys):
    v2 = as_v2(shutil.copytree(v3_reference, tmp_path / "v2"))
    before = tree_bytes(v2)
    assert main(["upgrade", str(v2), "--compression", "zip"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "keeps its EXR codec (none)" in err
    assert tree_bytes(v2) == before
