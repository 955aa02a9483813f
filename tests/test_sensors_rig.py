"""Rigs and stereo: extrinsics, disparity against the closed form, file names, dataset.json, loader pairs."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
import torch
from conftest import TINY

from worldgen import writer
from worldgen.data import WorldGenDataset
from worldgen.format import SHARDS_DIR, plan_of
from worldgen.generators import generate_scene
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.sensors import pipeline
from worldgen.spec import SpecError, validate_data

RIG = [
    {"kind": "stereo", "name": "front", "baseline": 0.1, "position": [-0.05, 0.0, 0.0]},
    {"kind": "camera", "name": "back", "rotation": [0.0, 180.0, 0.0]},
    {"kind": "camera", "name": "left", "rotation": [0.0, -90.0, 0.0], "resolution": [40, 30], "fov": 70.0},
    {"kind": "camera", "name": "right", "rotation": [0.0, 90.0, 0.0]},
    {"kind": "tof", "name": "l5", "attach": "front_left", "samples_per_zone": 4},
]


def rig_spec(sensors=RIG, **dataset):
    data = tomllib.loads(TINY)
    data["sensors"] = sensors
    data["dataset"].update(dataset)
    return validate_data(data, "rig-test")


def test_rig_cameras_ride_on_the_trajectory():
    spec = rig_spec()
    scene = generate_scene(spec, 0)
    names = [c.name for c in scene.cameras]
    assert names == ["front_left", "front_right", "back", "left", "right"]
    base = validate_data(tomllib.loads(TINY), "plain")
    rig_pose = generate_scene(base, 0).cameras[0].poses  # the [camera] trajectory alone: cam0
    cams = {c.name: c for c in scene.cameras}
    for f in range(spec.dataset.frames):
        fwd = rig_pose[f][:3, 2]
        right = rig_pose[f][:3, 0]
        assert np.allclose(cams["back"].poses[f][:3, 2], -fwd)
        assert np.allclose(cams["right"].poses[f][:3, 2], right)
        assert np.allclose(cams["left"].poses[f][:3, 2], -right)
        left_c, right_c = cams["front_left"].poses[f][:3, 3], cams["front_right"].poses[f][:3, 3]
        assert np.allclose(right_c - left_c, 0.1 * right)  # baseline along the left camera's +x
        assert np.allclose(left_c, rig_pose[f][:3, 3] - 0.05 * right)
    assert (cams["left"].width, cams["left"].height) == (40, 30)
    assert np.isclose(cams["left"].K[0, 0], 20 / np.tan(np.radians(35)))
    assert np.array_equal(cams["back"].K, cams["front_left"].K)  # inherited from [camera]


def test_stereo_disparity_is_the_closed_form_and_matches_reprojection():
    spec = rig_spec()
    scene = generate_scene(spec, 1)
    renderer = RaycastRenderer()
    left = pipeline.render_camera(spec, scene, 0, renderer, {"depth"})
    right = pipeline.render_camera(spec, scene, 1, renderer, {"depth"})
    cl, cr = scene.cameras[0], scene.cameras[1]
    K = cl.K
    H, W = cl.height, cl.width
    jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    for f in range(scene.frames):
        z, d = left[f]["depth"].astype(np.float64), left[f]["disparity"].astype(np.float64)
        hit = np.isfinite(z)
        assert hit.mean() > 0.5
        assert np.allclose(d[hit], K[0, 0] * 0.1 / z[hit], rtol=1e-6) and (d[~hit] == 0).all()
        # independent check: lift left pixels to 3-D, move them into the right camera, project
        X = np.stack([(jj - K[0, 2]) / K[0, 0] * z, (ii - K[1, 2]) / K[1, 1] * z, z], -1)[hit]
        T = np.linalg.inv(cr.poses[f]) @ cl.poses[f]
        Xr = X @ T[:3, :3].T + T[:3, 3]
        ur, vr = K[0, 0] * Xr[:, 0] / Xr[:, 2] + K[0, 2], K[1, 1] * Xr[:, 1] / Xr[:, 2] + K[1, 2]
        assert np.allclose(jj[hit] - ur, d[hit], atol=1e-3) and np.allclose(vr, ii[hit], atol=1e-6)
        zr = right[f]["depth"].astype(np.float64)
        ok = np.isfinite(zr)
        assert np.allclose(right[f]["disparity"][ok], K[0, 0] * 0.1 / zr[ok], rtol=1e-6)


def test_dataset_json_files_and_loader_pairs(tmp_path):
    spec = rig_spec(scenes=1, frames=2)
    out = tmp_path / "ds"
    meta = writer.dataset_metadata(spec)
    writer.prepare(out, meta)
    writer.write_shard(spec, 0, out)
    on_disk = json.loads((out / "dataset.json").read_text())
    cams = {c["name"]: c for c in on_disk["cameras"]}
    assert list(cams) == ["front_left", "front_right", "back", "left", "right"]
    assert cams["front_left"]["stereo"] == {"partner": "front_right", "side": "left", "baseline": 0.1}
    assert (cams["left"]["width"], cams["left"]["height"]) == (40, 30)
    assert cams["front_left"]["tof"]["zones"] == 8 and "tof" not in cams["back"]
    mods = {c: [m["name"] for m in cams[c]["modalities"]] for c in cams}
    assert "disparity" in mods["front_right"] and "disparity" not in mods["back"]
    assert "tof_image" in mods["front_left"] and "tof_depth" not in mods["front_right"]
    shapes = {m["name"]: m["shape"] for m in cams["front_left"]["modalities"]}
    assert shapes["tof_histogram"] == [8, 8, 100] and shapes["tof_zones"] == [8, 8, 4] and shapes["rgb"] == [36, 48, 3]
    assert plan_of(on_disk).samples(0) == 2 * 5
    files = sorted(p.name for p in (out / SHARDS_DIR / "000000").iterdir())
    assert "000000-front_right-0001.disparity.exr" in files and "000000-left-0000.npz" in files

    stereo = WorldGenDataset(out, ["rgb", "depth", "disparity"], pairs="cameras")
    assert len(stereo) == 2  # one left/right pair per frame
    p = stereo[1]
    assert int(p["frame0"]["frame"]) == int(p["frame1"]["frame"]) == 1
    expected = torch.eye(4, dtype=torch.float64)
    expected[0, 3] = -0.1  # a left-camera point seen from the right camera: x - b
    assert torch.allclose(p["T_1_0"], expected, atol=1e-9)
    assert p["frame0"]["disparity"].shape == (1, 36, 48)

    with_tof = WorldGenDataset(out, ["rgb", "tof_depth", "tof_status", "tof_image"])
    assert {it.camera for it in with_tof.items} == {"front_left"}
    s = with_tof[0]
    assert s["tof_depth"].shape == (8, 8) and s["tof_status"].dtype == torch.uint8
    assert s["tof_image"].shape == (1, 36, 48)
    frames = WorldGenDataset(out, ["rgb", "tof_image"], pairs=True)  # consecutive frames of a view, with L5
    assert len(frames) == 1 and frames[0]["frame0"]["tof_image"].shape == (1, 36, 48)
    rig_pairs = WorldGenDataset(out, ["rgb"], pairs="cameras", camera_pairs=[("front_left", "right")])
    assert len(rig_pairs) == 2
    with pytest.raises(ValueError, match="camera 'back' has no"):
        WorldGenDataset(out, ["disparity"], cameras=["back"])


@pytest.mark.parametrize(
    "sensors, message",
    [
        ([{"kind": "tof", "name": "l5", "attach": "nope"}], r"sensors: \[0\]\.attach: no camera named 'nope'"),
        ([{"kind": "camera", "name": "a"}, {"kind": "camera", "name": "a"}], "name 'a' is used twice"),
        ([{"kind": "stereo", "name": "s", "baseline": 0.1}, {"kind": "camera", "name": "s_left"}], "used twice"),
        ([{"kind": "camera", "name": "bad-name"}], r"sensors\[0\]\.name: String should match"),
        ([{"kind": "stereo", "name": "s", "baseline": 0.0}], r"sensors\[0\]\.baseline: Input should be greater than 0"),
        ([{"kind": "tof", "name": "a"}, {"kind": "tof", "name": "b"}], "already carries ToF 'a'"),
        ([{"kind": "tof", "name": "a", "max_range": 4.01}], "not a whole number of bin_width"),
        ([{"kind": "lidar", "name": "a"}], "does not match any of the expected tags"),
    ],
)
def test_bad_sensor_tables_fail_with_one_line(sensors, message):
    with pytest.raises(SpecError, match=message) as e:
        rig_spec(sensors)
    assert "\n" not in str(e.value)


def test_rig_needs_a_pinhole_camera_for_stereo_and_overrides():
    data = tomllib.loads(TINY)
    data["camera"] = {**data["camera"], "model": "fisheye_equidistant"}
    data["camera"].pop("fov")
    data["sensors"] = [{"kind": "stereo", "name": "s", "baseline": 0.1}]
    with pytest.raises(SpecError, match="camera 's_left': a stereo pair needs camera.model = 'pinhole'"):
        validate_data(data, "rig-test")
    data["sensors"] = [{"kind": "camera", "name": "a"}, {"kind": "tof", "name": "t", "attach": "a"}]
    spec = validate_data(data, "rig-test")  # an inherited fisheye camera with a ToF is fine
    assert [c.model for c in generate_scene(spec, 0).cameras] == ["fisheye_equidistant"]
