"""The 8x8 / 4x4 ToF ("L5"): checked against closed forms of planes at known distances, never against itself."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from worldgen.renderers.raycast import RaycastRenderer
from worldgen.scene import Camera, Material, Scene, SceneObject
from worldgen.sensors import rig, tof
from worldgen.spec.sensors import TofSensor
from worldgen.transforms import pose_matrix


def plate(name: str, iid: int, z: float, x_range=(-50.0, 50.0), frames: int = 1) -> SceneObject:
    """A fronto-parallel rectangle at depth z (the test cameras look along world +z), spanning x_range."""
    x0, x1 = x_range
    mesh = trimesh.Trimesh(
        [[x0, -50, 0], [x1, -50, 0], [x1, 50, 0], [x0, 50, 0]], [[0, 1, 2], [0, 2, 3]], process=False
    )
    return SceneObject(name, mesh, np.repeat(pose_matrix((0, 0, z))[None], frames, 0), iid, 1, Material(name))


def host_camera(width=320, height=320, fov=45.0, frames=1) -> Camera:
    f = (width / 2) / math.tan(math.radians(fov) / 2)
    K = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
    return Camera("cam0", width, height, K, np.repeat(np.eye(4)[None], frames, 0))


def reading(objects, sensor: TofSensor, host=None, rng_seed=0, sigma=0.0, zone_p=0.0, frame_p=0.0):
    host = host or host_camera()
    cam = rig.tof_camera(sensor, host)
    scene = Scene(0, 0, 10.0, 1, objects, [cam], class_names=["background", "thing"])
    depth = RaycastRenderer().render(scene, 0, {"depth"})[0]["depth"]
    return tof.read(depth, sensor, sigma, zone_p, frame_p, np.random.default_rng(rng_seed)), depth


def sensor(**kw) -> TofSensor:
    return TofSensor(kind="tof", name="l5", **kw)


@pytest.mark.parametrize("zones", [8, 4])
@pytest.mark.parametrize("distance", [0.37, 1.5, 3.21])
def test_plane_gives_its_distance_in_every_zone(zones, distance):
    out, _ = reading([plate("wall", 1, distance)], sensor(zones=zones))
    assert out["tof_depth"].shape == (zones, zones) and out["tof_histogram"].shape == (zones, zones, 100)
    assert (out["tof_status"] == tof.STATUS_VALID).all()
    assert np.abs(out["tof_depth"] - distance).max() <= 0.04 / 2 + 1e-6  # quantised to the nearest 4 cm bin
    q = out["tof_depth"] / 0.04
    assert np.allclose(q, np.round(q), atol=1e-4)  # multiples of 4 cm
    k = int(distance // 0.04)  # every return falls into the bin holding the distance
    hist = out["tof_histogram"]
    assert np.all(hist[..., k] > 0) and np.allclose(hist.sum(-1), hist[..., k])
    assert np.allclose(hist[..., k], 1 / distance**2, rtol=1e-5)  # every ray returns, weight (1 m / z)^2


def test_beyond_range_is_invalid():
    out, _ = reading([plate("far", 1, 5.0)], sensor())
    assert (out["tof_status"] == tof.STATUS_NO_TARGET).all()
    assert (out["tof_depth"] == 0).all() and (out["tof_histogram"] == 0).all()
    out, _ = reading([], sensor())  # nothing at all
    assert (out["tof_status"] == tof.STATUS_NO_TARGET).all()


def _split_x(near: float, fraction_of_column_3: float, s: int = 16) -> float:
    """World x at depth ``near`` of the ray through ToF pixel column 3*s + fraction*s (8x8 zones, 45°)."""
    n = 8 * s
    f = (n / 2) / math.tan(math.radians(22.5))
    return near * (3 * s + fraction_of_column_3 * s - n / 2) / f


def test_zone_half_near_half_far_reports_the_stronger_return():
    near, far = 1.01, 2.53
    # the near plate covers pixel columns < 3*16 + 8: zone column 3 is exactly half near, half far
    objs = [plate("far", 1, far), plate("near", 2, near, (-50.0, _split_x(near, 0.5)))]
    out, depth = reading(objs, sensor())
    zone_rays = tof.zone_samples(depth, 8)[:, 3]
    assert np.allclose(np.sort(zone_rays, axis=-1)[:, [0, -1]], [near, far])
    assert np.isclose((zone_rays < 2).mean(), 0.5)
    # inverse-square signal: the near half returns (2.53/1.01)^2 = 6.3x more photons, so it is the strongest return
    assert np.allclose(out["tof_depth"][:, 3], near, atol=0.02)
    h = out["tof_histogram"][:, 3]
    assert np.allclose(h[:, int(near / 0.04)], 0.5 / near**2) and np.allclose(h[:, int(far / 0.04)], 0.5 / far**2)
    assert np.allclose(out["tof_depth"][:, :3], near, atol=0.02) and np.allclose(
        out["tof_depth"][:, 4:], far, atol=0.02
    )
    # counting rays instead, the larger area wins: 3/4 of column 3 on the far plate
    objs = [plate("far", 1, far), plate("near", 2, near, (-50.0, _split_x(near, 0.25)))]
    out, _ = reading(objs, sensor(inverse_square=False))
    assert np.allclose(out["tof_depth"][:, 3], far, atol=0.02)


def test_too_few_returns_is_invalid():
    # a plate inside range covering only 1/16 of zone column 3's rays; min_returns = 0.1 rejects it
    n, s = 128, 16
    f = (n / 2) / math.tan(math.radians(22.5))
    x0, x1 = 1.0 * (3 * s - n / 2) / f, 1.0 * (3 * s + 1 - n / 2) / f
    out, _ = reading([plate("sliver", 1, 1.0, (x0, x1))], sensor(min_returns=0.1))
    assert (out["tof_status"] == tof.STATUS_NO_TARGET).all()
    out, _ = reading([plate("sliver", 1, 1.0, (x0, x1))], sensor(min_returns=0.05))
    assert (out["tof_status"][:, 3] == tof.STATUS_VALID).all() and np.allclose(out["tof_depth"][:, 3], 1.0)


def test_zone_rectangles_and_upsampled_image_on_a_320_px_45_degree_camera():
    t = sensor()
    host = host_camera()
    cam = rig.tof_camera(t, host)
    rects = tof.zone_rectangles(t, cam, host)
    r, c = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
    assert np.allclose(rects, np.stack([40 * c, 40 * r, 40 * c + 40, 40 * r + 40], -1), atol=1e-9)
    values = np.arange(64, dtype=np.float32).reshape(8, 8)
    image = tof.paint(values, tof.zone_index_image(t, cam, host))
    assert image.shape == (320, 320)
    assert np.array_equal(image, np.kron(values, np.ones((40, 40), np.float32)))  # 40x40 px patches


def test_zone_rectangles_on_a_wider_camera_and_a_rotated_tof():
    t = sensor(zones=4)
    host = host_camera(200, 100, fov=90.0)  # f = 100 px
    rects = tof.zone_rectangles(t, rig.tof_camera(t, host), host)
    edges = 100 + 100 * math.tan(math.radians(22.5)) * np.linspace(-1, 1, 5)  # u = cx + f tan(angle)
    assert np.allclose(rects[0, :, 0], edges[:-1]) and np.allclose(rects[0, :, 2], edges[1:])
    vedges = 50 + 100 * math.tan(math.radians(22.5)) * np.linspace(-1, 1, 5)
    assert np.allclose(rects[:, 0, 1], vedges[:-1]) and np.allclose(rects[:, 0, 3], vedges[1:])
    # yawed 10° to the right (about the camera's y axis): the centre ray lands at u = cx + f tan(10°)
    t2 = sensor(zones=4, rotation=(0.0, 10.0, 0.0))
    index = tof.zone_index_image(t2, rig.tof_camera(t2, host), host)
    u_centre = 100 + 100 * math.tan(math.radians(10.0))
    row = index[50]
    right_half = np.flatnonzero((row >= 0) & (row % 4 >= 2))  # zone columns 2, 3: right of the ToF's axis
    assert right_half.min() == math.ceil(u_centre - 0.5)  # first pixel centre at or right of the axis
    left = row[: math.ceil(u_centre - 0.5)]
    assert np.all((left < 0) | (left % 4 < 2))


def test_noise_and_dropout_follow_the_spec_and_are_reproducible():
    t = sensor()
    depth = np.full((128, 128), 2.0)
    draws = [tof.read(depth, t, 0.4, 0.1, 0.0, np.random.default_rng(k)) for k in range(60)]
    again = tof.read(depth, t, 0.4, 0.1, 0.0, np.random.default_rng(7))
    assert all(np.array_equal(again[key], draws[7][key]) for key in again)
    status = np.stack([d["tof_status"] for d in draws])
    values = np.stack([d["tof_depth"] for d in draws])
    assert abs((status == tof.STATUS_NO_SIGNAL).mean() - 0.1) < 0.025  # 3840 zones: ~5 sigma
    v = values[status == tof.STATUS_VALID]
    assert abs(v.mean() - 2.0) < 0.03 and abs(v.std() - math.sqrt(0.4**2 + 0.04**2 / 12)) < 0.03
    assert (values[status != tof.STATUS_VALID] == 0).all()
    frames = [tof.read(depth, t, 0.0, 0.0, 0.1, np.random.default_rng(k))["tof_status"] for k in range(400)]
    whole = np.array([(f == tof.STATUS_NO_SIGNAL).all() for f in frames])
    assert np.array_equal(whole, np.array([(f == tof.STATUS_NO_SIGNAL).any() for f in frames]))
    assert 0.06 < whole.mean() < 0.14
