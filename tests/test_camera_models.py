"""Camera projection models: closed forms, round trips, and the ray-cast renderer under each model."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from worldgen import camera_models as cm
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.scene import Camera, Material, Scene, SceneObject
from worldgen.transforms import look_at, pose_matrix

W, H = 40, 30


def K_of(f: float, width: int = W, height: int = H) -> np.ndarray:
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


MODEL_K = {
    "pinhole": K_of(30.0),
    "orthographic": K_of(20.0),  # 20 px per metre
    "fisheye_equidistant": cm.fisheye_K("fisheye_equidistant", W, H, math.radians(180)),
    "fisheye_equisolid": cm.fisheye_K("fisheye_equisolid", W, H, math.radians(180)),
    "equirectangular": cm.full_panorama_K(W, H),
}


@pytest.mark.parametrize("model", cm.MODELS)
def test_round_trip_pixels_to_rays_to_pixels(model):
    uv = cm.pixel_centres(W, H)
    origins, d, valid = cm.unproject(model, MODEL_K[model], uv)
    points = origins + 2.5 * d  # any point along each ray projects back to its pixel
    back, ok = cm.project(model, MODEL_K[model], points)
    assert ok[valid].all()
    np.testing.assert_allclose(back[valid], uv[valid], atol=1e-9)
    assert valid.sum() > 0.5 * len(uv)


@pytest.mark.parametrize("model", cm.MODELS)
def test_round_trip_points_to_pixels_to_rays(model):
    rng = np.random.default_rng(0)
    p = rng.uniform([-1, -1, 0.2], [1, 1, 3], size=(200, 3))
    K = MODEL_K[model]
    uv, ok = cm.project(model, K, p)
    assert ok.all()
    o, d, valid = cm.unproject(model, K, uv)
    assert valid.all()
    # the point lies on the ray: (p - o) is parallel to d, in front
    rel = p - o
    cross = np.cross(rel, d)
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    assert (np.einsum("ij,ij->i", rel, d) > 0).all()


@pytest.mark.parametrize("model", cm.MODELS)
def test_points_at_depth_inverts_projection_and_depth(model):
    rng = np.random.default_rng(1)
    p = rng.uniform([-1, -1, 0.2], [1, 1, 3], size=(200, 3))
    K = MODEL_K[model]
    uv, ok = cm.project(model, K, p)
    assert ok.all()
    np.testing.assert_allclose(cm.points_at_depth(model, K, uv, cm.depth_of(model, p)), p, atol=1e-9)


def test_known_angles():
    f = 10.0
    K = K_of(f)
    side = np.array([[1.0, 0.0, 0.0]])  # 90 degrees off axis, to the right
    uv, ok = cm.project("fisheye_equidistant", K, side)
    assert ok[0] and uv[0] == pytest.approx([W / 2 + f * math.pi / 2, H / 2])
    uv, ok = cm.project("fisheye_equisolid", K, side)
    assert ok[0] and uv[0] == pytest.approx([W / 2 + 2 * f * math.sin(math.pi / 4), H / 2])
    # 30 degrees downwards (+y) in the equidistant model: r = f * pi/6 along +v
    down = np.array([[0.0, math.sin(math.pi / 6), math.cos(math.pi / 6)]])
    uv, _ = cm.project("fisheye_equidistant", K, down)
    assert uv[0] == pytest.approx([W / 2, H / 2 + f * math.pi / 6])
    # beyond max_angle: not visible
    _, ok = cm.project("fisheye_equidistant", K, side, max_angle=math.radians(60))
    assert not ok[0]
    # a full panorama: right = quarter turn, behind = the seam, up = top row
    Kp = cm.full_panorama_K(W, H)
    uv, ok = cm.project("equirectangular", Kp, np.array([[1.0, 0, 0], [0, 0, -1.0], [0, -1.0, 0], [0, 0, 1.0]]))
    assert ok.all()
    np.testing.assert_allclose(uv, [[W * 3 / 4, H / 2], [W, H / 2], [W / 2, 0.0], [W / 2, H / 2]], atol=1e-12)
    # orthographic: independent of z, 1/fx metres per pixel
    uv, ok = cm.project("orthographic", K_of(20.0), np.array([[0.5, -0.25, 1.0], [0.5, -0.25, 7.0]]))
    np.testing.assert_allclose(uv, [[W / 2 + 10, H / 2 - 5]] * 2)
    _, ok = cm.project("orthographic", K_of(20.0), np.array([[0.0, 0.0, -1.0]]))
    assert not ok[0]


def test_unproject_closed_forms():
    f = 12.0
    o, d, valid = cm.unproject("fisheye_equidistant", K_of(f), np.array([[W / 2 + f * 0.5, H / 2]]))
    np.testing.assert_allclose(d[0], [math.sin(0.5), 0.0, math.cos(0.5)])
    o, d, valid = cm.unproject("fisheye_equisolid", K_of(f), np.array([[W / 2, H / 2 + 2 * f * math.sin(0.25)]]))
    np.testing.assert_allclose(d[0], [0.0, math.sin(0.5), math.cos(0.5)])
    _, _, valid = cm.unproject("fisheye_equisolid", K_of(f), np.array([[W / 2 + 2.5 * f, H / 2]]))
    assert not valid[0]  # r > 2f: outside the equisolid disc
    o, d, _ = cm.unproject("orthographic", K_of(20.0), np.array([[W / 2 + 10, H / 2 + 4]]))
    np.testing.assert_allclose(o[0], [0.5, 0.2, 0.0])
    np.testing.assert_allclose(d[0], [0.0, 0.0, 1.0])
    assert cm.depth_of("pinhole", [[3.0, 4.0, 2.0]])[0] == 2.0
    assert cm.depth_of("equirectangular", [[3.0, 4.0, 0.0]])[0] == 5.0


def test_unknown_model_is_one_clear_error():
    with pytest.raises(ValueError, match="unknown camera model 'fish'"):
        Camera("c", 4, 4, K_of(1.0, 4, 4), np.eye(4)[None], model="fish")


# ------------------------------------------------------------------- the ray-cast renderer per model


def _scene(objects, cam: Camera) -> Scene:
    return Scene(
        index=0,
        seed=0,
        fps=10.0,
        frames=len(cam.poses),
        objects=objects,
        cameras=[cam],
        class_names=["background", "thing"],
    )


def _obj(name, mesh, frames, instance_id=1, pose=None):
    pose = np.eye(4) if pose is None else pose
    return SceneObject(name, mesh, np.repeat(pose[None], frames, axis=0), instance_id, 1, Material(name))


def test_orthographic_top_view_of_a_plane():
    """Camera 10 m above a ground plane looking down: depth 10 everywhere, a 1 m box spans fx pixels,
    and a 0.25 m camera translation gives exactly 0.25·fx pixels of flow."""
    fx = 8.0  # 0.125 m per pixel
    down = look_at((0, 0, 10.0), (0, 0, 0), up=(0, 1, 0))
    step = pose_matrix((0.25, 0.0, 0.0)) @ down
    cam = Camera("top", W, H, K_of(fx), np.stack([down, step]), model="orthographic")
    ground = trimesh.creation.box(extents=(40, 40, 0.01))
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    scene = _scene(
        [_obj("ground", ground, 2, 1, pose_matrix((0, 0, -0.005))), _obj("box", box, 2, 2, pose_matrix((0, 0, 0.5)))],
        cam,
    )
    out = RaycastRenderer().render(scene, 0, {"depth", "instance", "flow_fw"})[0]
    inst, depth = out["instance"], out["depth"]
    assert (inst == 2).sum() == pytest.approx(fx * fx, abs=0)  # 1 m x 1 m at 8 px/m: 64 pixels
    np.testing.assert_allclose(depth[inst == 1], 10.0, rtol=1e-9)
    np.testing.assert_allclose(depth[inst == 2], 9.0, rtol=1e-9)
    valid = out["flow_fw_valid"]
    assert valid.mean() > 0.9
    # camera moves +x in world; image x is world -x here (look_at down with up=+y), so points move +u
    x_img_in_world = down[:3, 0]
    expected = -0.25 * fx * float(x_img_in_world @ [1.0, 0.0, 0.0])
    np.testing.assert_allclose(out["flow_fw"][valid][:, 0], expected, atol=1e-5)
    np.testing.assert_allclose(out["flow_fw"][valid][:, 1], 0.0, atol=1e-5)


def _room(frames: int) -> SceneObject:
    return _obj("room", trimesh.creation.box(extents=(2.0, 2.0, 2.0)), frames)


@pytest.mark.parametrize("model", ["fisheye_equidistant", "fisheye_equisolid", "equirectangular"])
def test_wide_angle_depth_is_distance_inside_a_cube(model):
    """At the centre of a 2 m cube the wall along unit direction d is 1/max|d_i| away."""
    K = MODEL_K[model] if model == "equirectangular" else cm.fisheye_K(model, W, H, math.radians(200))
    pose = pose_matrix((0, 0, 0), Rotation.from_euler("xyz", [10, 20, 30], degrees=True))
    cam = Camera("c", W, H, K, pose[None], model=model, max_angle=math.radians(100))
    out = RaycastRenderer().render(_scene([_room(1)], cam), 0, {"depth", "instance"})[0]
    _, d, valid = cm.unproject(model, K, cm.pixel_centres(W, H), math.radians(100))
    d_world = d @ pose[:3, :3].T
    expected = 1.0 / np.abs(d_world).max(axis=1)
    depth = out["depth"].ravel()
    np.testing.assert_allclose(depth[valid], expected[valid], rtol=1e-6)
    assert np.isinf(depth[~valid]).all() and (out["instance"].ravel()[~valid] == 0).all()
    if model != "equirectangular":
        assert (~valid).any()  # the corners lie outside the image circle


def test_equirectangular_yaw_flow_is_a_shift():
    """Turning a full panorama about its vertical (camera y) axis by α shifts every pixel by α·fx."""
    K = cm.full_panorama_K(W, H)
    alpha = math.radians(9.0)  # one pixel at W = 40
    c0 = np.eye(4)
    c1 = pose_matrix((0, 0, 0), Rotation.from_rotvec([0, alpha, 0]))  # camera y is the rotation axis
    cam = Camera("c", W, H, K, np.stack([c0, c1]), model="equirectangular")
    out = RaycastRenderer().render(_scene([_room(2)], cam), 0, {"flow_fw"})[0]
    valid = out["flow_fw_valid"]
    # a right-handed turn about +y carries +z towards +x: the world appears to move to -lon
    u = cm.pixel_centres(W, H)[:, 0].reshape(H, W)
    expected_u = np.mod(u - alpha * K[0, 0], W) - u  # column 0 lands across the seam, at the right edge
    assert valid.all()
    np.testing.assert_allclose(out["flow_fw"][..., 0], expected_u, atol=1e-4)
    np.testing.assert_allclose(out["flow_fw"][..., 1], 0.0, atol=1e-4)
    assert out["flow_fw"][0, 0, 0] == pytest.approx(W - 1, abs=1e-4)


def test_fisheye_roll_flow_is_a_rotation_about_the_centre():
    model = "fisheye_equidistant"
    K = cm.fisheye_K(model, W, H, math.radians(170))
    alpha = math.radians(5.0)
    c1 = pose_matrix((0, 0, 0), Rotation.from_rotvec([0, 0, alpha]))
    cam = Camera("c", W, H, K, np.stack([np.eye(4), c1]), model=model, max_angle=math.radians(85))
    out = RaycastRenderer().render(_scene([_room(2)], cam), 0, {"flow_fw"})[0]
    uv = cm.pixel_centres(W, H) - K[:2, 2]
    rot = np.array([[math.cos(-alpha), -math.sin(-alpha)], [math.sin(-alpha), math.cos(-alpha)]])
    expected = (uv @ rot.T - uv).reshape(H, W, 2)
    valid = out["flow_fw_valid"]
    assert valid.sum() > 0.4 * W * H
    np.testing.assert_allclose(out["flow_fw"][valid], expected[valid], atol=1e-4)


def test_per_frame_intrinsics_zoom_flow():
    """A static camera zooming from f to 1.5f: flow = (uv - c)·0.5 for every pixel that stays in view."""
    f0, zoom = 20.0, 1.5  # no pixel lands exactly on the image border
    pose = look_at((0, 0, 5.0), (0, 0, 0), up=(0, 1, 0))
    Ks = np.stack([K_of(f0), K_of(zoom * f0)])
    cam = Camera("zoom", W, H, Ks[0], np.stack([pose, pose]), K_frames=Ks)
    ground = _obj("ground", trimesh.creation.box(extents=(40, 40, 0.01)), 2)
    out = RaycastRenderer().render(_scene([ground], cam), 0, {"flow_fw", "depth"})
    valid = out[0]["flow_fw_valid"]
    uv = (cm.pixel_centres(W, H) - [W / 2, H / 2]).reshape(H, W, 2)
    np.testing.assert_allclose(out[0]["flow_fw"][valid], (zoom - 1) * uv[valid], atol=1e-5)
    lands = zoom * uv + [W / 2, H / 2]
    inside = (lands[..., 0] >= 0) & (lands[..., 0] < W) & (lands[..., 1] >= 0) & (lands[..., 1] < H)
    assert np.array_equal(valid, inside)
    assert cam.intrinsics(1)[0, 0] == zoom * f0


# ------------------------------------------------------------------- spec -> scene camera


def _spec(**camera):
    from worldgen.spec import validate_data

    data = {
        "dataset": {"name": "t", "seed": 1, "scenes": 1, "frames": 5},
        "generator": {"kind": "pile"},
        "camera": {"resolution": [40, 30], "motion": "static", **camera},
    }
    return validate_data(data, "t.toml")


def test_spec_camera_models_give_closed_form_intrinsics():
    from worldgen.generators.common import make_camera

    cam = make_camera(_spec(model="orthographic", metres_per_pixel=0.5), 0)
    assert cam.model == "orthographic" and cam.K[0, 0] == 2.0 and cam.K[0, 2] == 20.0
    cam = make_camera(_spec(model="equirectangular"), 0)
    np.testing.assert_allclose(cam.K, cm.full_panorama_K(40, 30))
    cam = make_camera(_spec(model="fisheye_equidistant", fisheye_fov=180), 0)
    assert cam.K[0, 0] == pytest.approx(20 / (math.pi / 2)) and cam.max_angle == pytest.approx(math.pi / 2)
    cam = make_camera(_spec(fov_keyframes=[{"frame": 1, "fov": 90}, {"frame": 3, "fov": 60}]), 0)
    f90, f60 = 20 / math.tan(math.radians(45)), 20 / math.tan(math.radians(30))
    np.testing.assert_allclose(cam.K_frames[:, 0, 0], [f90, f90, (f90 + f60) / 2, f60, f60])
    assert make_camera(_spec(), 0).K_frames is None


@pytest.mark.parametrize(
    "camera, message",
    [
        ({"model": "pinhole", "metres_per_pixel": 0.1}, "metres_per_pixel is for model = 'orthographic'"),
        ({"model": "equirectangular", "fisheye_fov": 180}, "fisheye_fov is for the fisheye models"),
        ({"fov": 50, "fov_keyframes": [{"frame": 0, "fov": 40}]}, "fov_keyframes needs model = 'pinhole'"),
        ({"fstop": 2.8}, "fstop and focus_distance must be given together"),
        ({"model": "kaleidoscope"}, "camera.model"),
    ],
)
def test_spec_camera_errors_are_one_line(camera, message):
    from worldgen.spec import SpecError

    with pytest.raises(SpecError, match=message) as e:
        _spec(**camera)
    assert "\n" not in str(e.value)
