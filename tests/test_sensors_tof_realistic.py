"""The realistic VL53L5CX model: photon counts, range noise, thresholds, two targets, timing; checked against
closed forms of plates at known distances and reflectances, never against the code's own output."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from conftest import SPECS
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from worldgen import writer
from worldgen.data import WorldGenDataset
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.scene import Camera, Material, Scene, SceneObject
from worldgen.sensors import rig, tof
from worldgen.spec import load_spec
from worldgen.spec.sensors import RealisticTof, TofSensor
from worldgen.transforms import pose_matrix


def plate(
    iid: int, z: float, color=(1.0, 1.0, 1.0), x_range=(-50.0, 50.0), metallic=0.0, roughness=0.5, tilt_deg=0.0
) -> SceneObject:
    x0, x1 = x_range
    mesh = trimesh.Trimesh(
        [[x0, -50, 0], [x1, -50, 0], [x1, 50, 0], [x0, 50, 0]], [[0, 1, 2], [0, 2, 3]], process=False
    )
    pose = pose_matrix((0, 0, z), Rotation.from_euler("y", tilt_deg, degrees=True))
    return SceneObject(f"p{iid}", mesh, pose[None], iid, 1, Material(f"m{iid}", color, roughness, metallic))


def sensor(**realistic) -> TofSensor:
    return TofSensor(kind="tof", name="l5", realistic=RealisticTof(**realistic))


def render(objects, t: TofSensor):
    host = Camera("cam0", 320, 320, np.array([[386.3, 0, 160], [0, 386.3, 160], [0, 0, 1.0]]), np.eye(4)[None])
    cam = rig.tof_camera(t, host)
    scene = Scene(0, 0, 10.0, 1, objects, [cam], class_names=["background", "thing"])
    a = RaycastRenderer().render(scene, 0, {"depth", "normals", "instance"})[0]
    gain = tof.ray_gain(
        a["normals"], a["instance"], {o.instance_id: o.material for o in objects}, cam.K, t.realistic.specular_ratio
    )
    return a["depth"], gain, cam


def mean_cos_per_zone(cam, zones=8) -> np.ndarray:
    """cos(angle to the axis) of every ToF ray, averaged per zone: a fronto-parallel plate's incidence."""
    n = cam.width
    jj, ii = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5)
    d = np.stack([jj, ii, np.ones_like(jj)], -1) @ np.linalg.inv(cam.K).T
    cos = 1.0 / np.linalg.norm(d, axis=-1)
    return tof.zone_samples(cos, zones).mean(-1)


@pytest.mark.parametrize("distance,grey", [(1.0, 1.0), (2.2, 0.5)])
def test_signal_photons_follow_reflectance_incidence_and_inverse_square(distance, grey):
    t = sensor()
    depth, gain, cam = render([plate(1, distance, (grey,) * 3)], t)
    out = tof.read_realistic(depth, gain, t, 0.0, 0.0, 0.0, np.random.default_rng(0))
    expected = 1000.0 * grey * mean_cos_per_zone(cam) / distance**2
    assert np.allclose(out["tof_signal"][..., 0], expected, rtol=1e-5)
    assert (out["tof_signal"][..., 1] == 0).all() and (out["tof_target_status"][..., 1] == tof.STATUS_NO_TARGET).all()
    sigma = 0.1 * np.sqrt(expected) / expected
    assert np.allclose(out["tof_sigma"][..., 0], sigma, rtol=1e-5)


def test_range_noise_grows_with_distance_and_falls_with_reflectance_and_ambient():
    t = sensor(pulse_width=0.5, max_sigma=10.0)  # wide pulses: the noise dominates the 4 cm quantum

    def spread(z, grey, ambient):
        depth, gain, _ = render([plate(1, z, (grey,) * 3)], t)
        vals = np.stack(
            [
                tof.read_realistic(depth, gain, t, ambient, 0, 0, np.random.default_rng(s))["tof_depth"]
                for s in range(40)
            ]
        )
        sig = tof.read_realistic(depth, gain, t, ambient, 0, 0, np.random.default_rng(0))["tof_sigma"][3, 3, 0]
        return float(vals[:, 3, 3].std()), float(sig)

    near, s_near = spread(1.0, 0.8, 0.0)
    far, s_far = spread(2.0, 0.8, 0.0)
    dark, s_dark = spread(1.0, 0.2, 0.0)
    lit, s_lit = spread(1.0, 0.8, 0.5)
    assert s_far == pytest.approx(2 * s_near, rel=0.05)  # N ~ 1/z^2: sigma = pulse / sqrt(N) ~ z without ambient
    assert s_dark == pytest.approx(2 * s_near, rel=1e-6)  # sigma ~ 1/sqrt(rho)
    assert s_lit > 1.2 * s_near
    for measured, model in [(near, s_near), (far, s_far), (dark, s_dark), (lit, s_lit)]:
        assert measured == pytest.approx(model, rel=0.35)  # 40 draws: the sample std within ~35 %


def test_no_target_threshold_is_the_snr():
    t = sensor()
    z = 2.0
    # SNR = sqrt(N) without ambient: N = 1000 rho cos / z^2 crosses min_snr^2 = 16 at rho = 16 z^2 / (1000 cos)
    _, _, cam = render([plate(1, z)], t)
    rho_edge = 16 * z**2 / (1000 * mean_cos_per_zone(cam)[3, 3])
    for rho, expect in [(rho_edge * 1.1, tof.STATUS_VALID), (rho_edge * 0.9, tof.STATUS_NO_TARGET)]:
        depth, gain, _ = render([plate(1, z, (rho,) * 3)], t)
        out = tof.read_realistic(depth, gain, t, 0.0, 0, 0, np.random.default_rng(0))
        assert out["tof_status"][3, 3] == expect
    depth, gain, _ = render([plate(1, z, (rho_edge * 1.1,) * 3)], t)  # ambient light lifts the threshold
    assert tof.read_realistic(depth, gain, t, 0.05, 0, 0, np.random.default_rng(0))["tof_status"][3, 3] == 255


def test_two_targets_strongest_first_with_their_statuses():
    t = sensor()
    n = 8 * 16
    f = (n / 2) / math.tan(math.radians(22.5))
    near, far = 1.0, 2.5
    x_split = near * (3 * 16 + 8 - n / 2) / f  # zone column 3: half near, half far
    objs = [plate(1, far), plate(2, near, x_range=(-50.0, x_split))]
    depth, gain, _ = render(objs, t)
    out = tof.read_realistic(depth, gain, t, 0.0, 0, 0, np.random.default_rng(0))
    col = out["tof_targets"][:, 3]
    assert (out["tof_target_status"][:, 3] == tof.STATUS_VALID).all()
    assert np.abs(col[:, 0] - near).max() < 0.1 and np.abs(col[:, 1] - far).max() < 0.15
    assert (out["tof_signal"][:, 3, 0] > out["tof_signal"][:, 3, 1]).all()
    assert np.array_equal(out["tof_depth"], out["tof_targets"][..., 0])


def test_metal_returns_only_near_normal_incidence():
    t = sensor()
    facing = render([plate(1, 1.0, (0.9,) * 3, metallic=1.0, roughness=0.05)], t)
    tilted = render([plate(1, 1.0, (0.9,) * 3, metallic=1.0, roughness=0.05, tilt_deg=40.0)], t)
    diffuse = render([plate(1, 1.0, (0.9,) * 3, tilt_deg=40.0)], t)
    status = {
        k: tof.read_realistic(d, g, t, 0.0, 0, 0, np.random.default_rng(0))["tof_status"]
        for k, (d, g, _) in {"facing": facing, "tilted": tilted, "diffuse": diffuse}.items()
    }
    assert status["facing"][3:5, 3:5].min() == tof.STATUS_VALID  # the axis sees the mirror
    assert (status["tilted"] == tof.STATUS_NO_TARGET).all()
    assert (status["diffuse"] == tof.STATUS_VALID).all()


def test_reading_times_at_15_hz_against_a_24_fps_camera():
    k, mid = tof.reading_times(8, 24.0, 15.0)
    # frame f at f/24 s carries the reading completed at floor(f * 15 / 24) / 15 s
    assert k.tolist() == [0, 0, 1, 1, 2, 3, 3, 4]
    assert np.allclose(mid, np.maximum((k - 0.5) / 15.0, 0.0))
    assert tof.reading_times(4, 60.0, 60.0)[0].tolist() == [0, 1, 2, 3]


def test_config_rules():
    with pytest.raises(ValidationError, match="15 Hz"):
        TofSensor(kind="tof", name="l5", realistic={"rate_hz": 30})
    TofSensor(kind="tof", name="l5", zones=4, realistic={"rate_hz": 60})
    with pytest.raises(ValidationError, match="noise_sigma"):
        TofSensor(kind="tof", name="l5", noise_sigma=0.1, realistic={})
    with pytest.raises(ValidationError, match="inverse_square"):
        TofSensor(kind="tof", name="l5", inverse_square=False, realistic={})


SMALL = ["dataset.scenes=1", "dataset.frames=3", "camera.resolution=[64,64]"]


def test_realistic_end_to_end_keeps_the_exact_reading_as_ground_truth(tmp_path):
    exact_spec = load_spec(SPECS / "tinydepth_pile.toml", SMALL + ["outputs.flow_fw=false", "outputs.flow_bw=false"])
    real_spec = load_spec(
        SPECS / "tinydepth_pile.toml",
        SMALL + ["outputs.flow_fw=false", "outputs.flow_bw=false", "sensors[0].realistic.ambient=0.02"],
    )
    roots = {}
    for name, spec in {"exact": exact_spec, "real": real_spec}.items():
        root = tmp_path / name
        writer.prepare(root, writer.dataset_metadata(spec))
        writer.write_shard(spec, 0, root)
        roots[name] = root
    meta = json.loads((roots["exact"] / "dataset.json").read_text())
    assert "realistic" not in meta["cameras"][0]["tof"]  # opt-in: exact datasets keep their metadata
    mods = ["tof_depth", "tof_status", "tof_exact", "tof_exact_status", "tof_targets", "tof_time"]
    real = WorldGenDataset(roots["real"], mods)
    exact = WorldGenDataset(roots["exact"], ["tof_depth", "tof_status"])
    for f in range(3):
        r, e = real[f], exact[f]
        assert np.array_equal(r["tof_exact"].numpy(), e["tof_depth"].numpy())
        assert np.array_equal(r["tof_exact_status"].numpy(), e["tof_status"].numpy())
        assert np.array_equal(r["tof_depth"].numpy(), r["tof_targets"].numpy()[..., 0])
    t = [real[f]["tof_time"].numpy() for f in range(3)]
    # 24 fps camera, 15 Hz sensor: frames 0 and 1 carry reading 0 (mid-integration clamped to 0), frame 2 reading 1
    assert np.allclose([x[0] for x in t], [0.0, 0.0, 0.5 / 15])
    assert np.allclose([x[1] for x in t], [0.0, 1 / 24, 2 / 24 - 1 / 15])
    assert np.array_equal(real[0]["tof_depth"].numpy(), real[1]["tof_depth"].numpy())  # one reading, two frames
