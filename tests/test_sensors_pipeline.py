"""Sensors through the shard writer and the loader: files, dataset.json, determinism, consistency of outputs."""

from __future__ import annotations

import json

import numpy as np
import torch
from conftest import SPECS, tree_bytes

from worldgen import writer
from worldgen.data import WorldGenDataset
from worldgen.format import SHARDS_DIR, read_npz
from worldgen.spec import load_spec

SMALL = ["dataset.scenes=1", "dataset.frames=3", "camera.resolution=[48,36]"]


def render(out, overrides=SMALL):
    spec = load_spec(SPECS / "sensors.toml", overrides)
    writer.prepare(out, writer.dataset_metadata(spec))
    writer.write_shard(spec, 0, out)
    return spec


def test_event_camera_lens_and_tof_end_to_end(tmp_path):
    out = tmp_path / "a"
    spec = render(out)
    meta = json.loads((out / "dataset.json").read_text())
    cams = {c["name"]: c for c in meta["cameras"]}
    assert list(cams) == ["dvs", "wide"]
    assert cams["wide"]["lens"]["k1"] == -0.18 and cams["dvs"]["events"]["pos_thres"] == 0.2
    assert cams["wide"]["tof"]["zones"] == 4
    shapes = {m["name"]: m["shape"] for m in cams["dvs"]["modalities"]}
    assert shapes["events_t"] == [-1] and shapes["event_voxel"] == [36, 48, 5] and shapes["event_frame"] == [36, 48, 2]

    npz = read_npz((out / SHARDS_DIR / "000000" / "000000-dvs-0000.npz").read_bytes())
    x, y, t, p = (npz[f"events_{k}"] for k in "xytp")
    assert x.dtype == np.uint16 and t.dtype == np.int64 and p.dtype == np.int8 and len(t) > 50
    assert t.min() >= 0 and t.max() <= round(1e6 / spec.dataset.fps) and np.all(np.diff(t) >= 0)
    assert set(np.unique(p)) <= {-1, 1} and x.max() < 48 and y.max() < 36

    ds = WorldGenDataset(out, ["event_frame", "event_voxel", "events_x", "events_y", "events_p"], cameras=["dvs"])
    s = ds[0]
    frame = np.zeros((2, 36, 48), np.int64)
    np.add.at(frame, ((s["events_p"] < 0).long().numpy(), s["events_y"].numpy(), s["events_x"].numpy()), 1)
    assert torch.equal(s["event_frame"], torch.from_numpy(frame))
    assert torch.allclose(s["event_voxel"].sum(0), (s["event_frame"][0] - s["event_frame"][1]).float(), atol=1e-4)
    assert len(ds[2]["events_x"]) == 0  # the last frame has no interval after it

    wide = WorldGenDataset(out, ["rgb", "depth", "instance", "flow_fw", "flow_fw_valid", "tof_image", "tof_depth"])
    assert {it.camera for it in wide.items} == {"wide"}
    w = wide[1]
    assert w["rgb"].shape == (3, 36, 48) and w["rgb"].min() >= 0 and w["rgb"].max() <= 1
    assert torch.isfinite(w["depth"]).float().mean() > 0.3
    valid = w["flow_fw_valid"][0]
    assert (w["flow_fw"][:, ~valid] == 0).all()
    painted = set(np.unique(w["tof_image"].numpy())) - {0.0}
    assert painted <= set(np.unique(w["tof_depth"].numpy()))  # the upsampled image only holds zone values


def test_sensor_datasets_are_byte_identical_across_runs(tmp_path):
    render(tmp_path / "a", SMALL[:2] + ["camera.resolution=[24,18]"])
    render(tmp_path / "b", SMALL[:2] + ["camera.resolution=[24,18]"])
    assert tree_bytes(tmp_path / "a") == tree_bytes(tmp_path / "b")
