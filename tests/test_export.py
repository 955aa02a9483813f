"""Exporters, each checked by an independent reader of its format.

The .flo/.dpt/.cam readers follow Sintel's SDK (sintel_io.py) and the Middlebury flow spec; the
KITTI decoders follow the KITTI devkit (flow = (png - 2^15) / 64, disparity = png / 256); COCO is
read back with pycocotools' COCO API and WebDataset tars with the webdataset package.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import cv2
import numpy as np
import pytest
import webdataset as wds
from conftest import TINY, render_in_process
from pycocotools.coco import COCO

from worldgen.data import WorldGenDataset
from worldgen.export import export_dataset
from worldgen.format import FormatError
from worldgen.spec import validate_data

TAG = 202021.25


def _render(root, data, name):
    return render_in_process(validate_data(data, name), root / name)


@pytest.fixture(scope="module")
def pile(tmp_path_factory):
    data = tomllib.loads(TINY)
    data["dataset"].update(scenes=2, frames=3)
    return _render(tmp_path_factory.mktemp("export"), data, "pile")


@pytest.fixture(scope="module")
def stereo(tmp_path_factory):
    data = tomllib.loads(TINY)
    data["dataset"].update(scenes=1, frames=2)
    data["sensors"] = [{"kind": "stereo", "name": "s", "baseline": 0.1}]
    return _render(tmp_path_factory.mktemp("export"), data, "stereo")


def _samples(root, modalities):
    ds = WorldGenDataset(root, modalities)
    return {(int(s["scene"]), ds.items[i].camera, int(s["frame"])): s for i, s in enumerate(ds)}


# --- independent readers ---------------------------------------------------------------------------


def read_flo(path):
    with open(path, "rb") as f:
        assert np.fromfile(f, "<f4", 1)[0] == TAG
        w, h = np.fromfile(f, "<i4", 2)
        return np.fromfile(f, "<f4", 2 * w * h).reshape(h, w, 2)


def read_dpt(path):
    with open(path, "rb") as f:
        assert np.fromfile(f, "<f4", 1)[0] == TAG
        w, h = np.fromfile(f, "<i4", 2)
        return np.fromfile(f, "<f4", w * h).reshape(h, w)


def read_cam(path):
    with open(path, "rb") as f:
        assert np.fromfile(f, "<f4", 1)[0] == TAG
        return np.fromfile(f, "<f8", 9).reshape(3, 3), np.fromfile(f, "<f8", 12).reshape(3, 4)


def read_kitti_flow(path):
    bgr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED).astype(np.float64)
    return (bgr[..., 2] - 2**15) / 64.0, (bgr[..., 1] - 2**15) / 64.0, bgr[..., 0] > 0


def srgb8(rgb):
    x = np.clip(rgb, 0, 1)
    return np.round(255 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055))


# --- tests -----------------------------------------------------------------------------------------


def test_sintel_round_trips_flow_depth_camera_and_images(pile, tmp_path):
    out = tmp_path / "sintel"
    assert export_dataset(pile, "sintel", out) == 6
    truth = _samples(pile, ["rgb", "depth", "flow_fw", "flow_fw_valid"])
    for (scene, cam, frame), s in truth.items():
        seq, name = f"{scene:06d}-{cam}", f"frame_{frame + 1:04d}"
        depth = read_dpt(out / "training/depth" / seq / f"{name}.dpt")
        assert np.array_equal(depth, s["depth"][0].numpy())
        K, N = read_cam(out / "training/camdata_left" / seq / f"{name}.cam")
        assert np.array_equal(K, s["K"].numpy()) and np.array_equal(N, s["world_to_camera"].numpy()[:3])
        for p in ("clean", "final"):
            img = cv2.imread(str(out / "training" / p / seq / f"{name}.png"))[..., ::-1]
            assert np.abs(img - srgb8(s["rgb"].numpy().transpose(1, 2, 0))).max() <= 1
        flo = out / "training/flow" / seq / f"{name}.flo"
        if frame == 2:
            assert not flo.exists()  # Sintel: F frames, F-1 flows
            continue
        flow = read_flo(flo)
        surface = np.isfinite(s["depth"][0].numpy())
        assert np.array_equal(flow[surface], s["flow_fw"].numpy().transpose(1, 2, 0)[surface])
        assert np.all(np.abs(flow[~surface]) > 1e9)  # Middlebury "unknown"
        occ = cv2.imread(str(out / "training/occlusions" / seq / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        valid = s["flow_fw_valid"][0].numpy()
        assert np.array_equal(occ == 255, surface & ~valid)


def test_kitti_flow_and_disparity_within_the_format_precision(stereo, tmp_path):
    out = tmp_path / "kitti"
    n = export_dataset(stereo, "kitti", out)
    index = json.loads((out / "index.json").read_text())
    assert n == len(index) == 2  # two cameras x (2 frames -> 1 pair)
    truth = _samples(stereo, ["rgb", "flow_fw", "flow_fw_valid", "disparity"])
    for entry in index:
        s = truth[(entry["scene"], entry["camera"], entry["frame"])]
        nxt = truth[(entry["scene"], entry["camera"], entry["frame"] + 1)]
        u, v, ok = read_kitti_flow(out / "training/flow_occ" / f"{entry['id']}_10.png")
        valid = s["flow_fw_valid"][0].numpy()
        assert np.array_equal(ok, valid) and valid.any()
        fu, fv = s["flow_fw"][0].numpy(), s["flow_fw"][1].numpy()
        assert np.abs(u - fu)[valid].max() <= 1 / 128 + 1e-9 and np.abs(v - fv)[valid].max() <= 1 / 128 + 1e-9
        noc = cv2.imread(str(out / "training/flow_noc" / f"{entry['id']}_10.png"), cv2.IMREAD_UNCHANGED)
        assert noc.dtype == np.uint16 and noc.shape[2] == 3
        disp = cv2.imread(str(out / "training/disp_occ_0" / f"{entry['id']}_10.png"), cv2.IMREAD_UNCHANGED)
        d = s["disparity"][0].numpy()
        assert disp.dtype == np.uint16 and np.array_equal(disp > 0, d > 0) and (d > 0).any()
        assert np.abs(disp / 256.0 - d)[d > 0].max() <= 1 / 512 + 1e-6
        img11 = cv2.imread(str(out / "training/image_2" / f"{entry['id']}_11.png"))[..., ::-1]
        assert np.abs(img11 - srgb8(nxt["rgb"].numpy().transpose(1, 2, 0))).max() <= 1


def test_coco_masks_decode_to_the_instance_ids(pile, tmp_path):
    out = tmp_path / "coco"
    assert export_dataset(pile, "coco", out) == 6
    coco = COCO(str(out / "annotations/instances.json"))
    truth = _samples(pile, ["rgb", "instance", "semantic"])
    meta = json.loads((pile / "dataset.json").read_text())
    assert {c["name"] for c in coco.loadCats(coco.getCatIds())} == set(meta["class_names"][1:])
    checked = 0
    for img in coco.loadImgs(coco.getImgIds()):
        s = truth[(img["scene"], img["camera"], img["frame"])]
        inst, sem = s["instance"][0].numpy(), s["semantic"][0].numpy()
        anns = coco.loadAnns(coco.getAnnIds(imgIds=img["id"]))
        assert sorted(a["instance_id"] for a in anns) == sorted(set(np.unique(inst)) - {0})
        for a in anns:
            mask = coco.annToMask(a).astype(bool)
            assert np.array_equal(mask, inst == a["instance_id"])
            assert np.all(sem[mask] == a["category_id"])
            ys, xs = np.nonzero(mask)
            assert a["bbox"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
            assert a["area"] == mask.sum()
            checked += 1
        assert cv2.imread(str(out / img["file_name"])).shape[:2] == inst.shape
    assert checked > 0


def test_webdataset_tars_stream_exact_arrays(pile, tmp_path):
    out = tmp_path / "wds"
    assert export_dataset(pile, "webdataset", out) == 6
    tars = sorted(str(p) for p in out.glob("*.tar"))
    assert len(tars) == 2  # one per WorldGen shard
    truth = _samples(pile, ["rgb", "depth", "flow_fw", "instance", "flow_fw_valid"])
    seen = 0
    for sample in wds.WebDataset(tars, shardshuffle=False).decode():
        meta = sample["meta.json"]
        s = truth[(meta["scene"], meta["camera"], meta["frame"])]
        assert np.array_equal(sample["depth.npy"], s["depth"][0].numpy())
        assert np.array_equal(sample["flow_fw.npy"], s["flow_fw"].numpy().transpose(1, 2, 0))
        assert sample["instance.npy"].dtype == np.uint32
        assert np.array_equal(sample["instance.npy"], s["instance"][0].numpy())
        assert np.array_equal(sample["flow_fw_valid.npy"], s["flow_fw_valid"][0].numpy())
        assert np.array_equal(sample["rgb.npy"], s["rgb"].numpy().transpose(1, 2, 0))
        assert np.allclose(meta["K"], s["K"].numpy())
        seen += 1
    assert seen == 6
    again = tmp_path / "wds2"
    export_dataset(pile, "webdataset", again)
    assert all((out / p.name).read_bytes() == p.read_bytes() for p in again.glob("*.tar"))  # deterministic bytes


def test_bad_exports_fail_with_one_line_and_write_nothing(pile, tmp_path):
    data_dir = tmp_path / "sintel-out"
    data = tomllib.loads(TINY)
    data["dataset"].update(scenes=1, frames=2)
    data["outputs"] = {"depth": False}
    nodepth = _render(tmp_path, data, "nodepth")
    with pytest.raises(FormatError, match="sintel export needs depth"):
        export_dataset(nodepth, "sintel", data_dir)
    assert not data_dir.exists() and not list(tmp_path.glob(".sintel-out*"))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "worldgen.cli.main",
            "export",
            str(pile),
            "--to",
            "coco",
            "--out",
            str(tmp_path / "full"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "not an empty folder" in r.stderr
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "worldgen.cli.main",
            "export",
            str(tmp_path / "none"),
            "--to",
            "kitti",
            "--out",
            str(tmp_path / "k"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "dataset.json" in r.stderr
    assert not (tmp_path / "k").exists() and not list(tmp_path.glob(".k.tmp-*"))


def test_fisheye_is_refused_for_pinhole_formats(tmp_path):
    data = tomllib.loads(TINY)
    data["dataset"].update(scenes=1, frames=2)
    data["camera"] = {**data["camera"], "model": "fisheye_equidistant"}
    data["camera"].pop("fov")
    fish = _render(tmp_path, data, "fish")
    with pytest.raises(FormatError, match="needs pinhole cameras"):
        export_dataset(fish, "kitti", tmp_path / "k")
    assert export_dataset(fish, "coco", tmp_path / "c") == 2  # COCO has no camera model
