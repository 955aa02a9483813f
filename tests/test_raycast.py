"""Ray-cast GT renderer: every check is against an independent closed form, never the renderer itself."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from worldgen.renderers import raycast
from worldgen.renderers.raycast import MODALITIES, RaycastRenderer
from worldgen.scene import Camera, Light, Material, Scene, SceneObject
from worldgen.transforms import look_at, pose_matrix

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")  # inf depth etc. must not warn

# ----------------------------------------------------------------------------- helpers


def intrinsics(width: int, height: int, f: float, cx: float | None = None, cy: float | None = None) -> np.ndarray:
    return np.array(
        [[f, 0.0, width / 2 if cx is None else cx], [0.0, f, height / 2 if cy is None else cy], [0.0, 0.0, 1.0]]
    )


def camera(width: int, height: int, poses, f: float = 100.0, **kw) -> Camera:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim == 2:
        poses = poses[None]
    return Camera("cam", width, height, intrinsics(width, height, f, **kw), poses)


def quad(size_x: float, size_y: float | None = None, divisions: int = 1) -> trimesh.Trimesh:
    """Rectangle in the local z=0 plane, centred at the origin, normal +z, split into a grid."""
    size_y = size_x if size_y is None else size_y
    xs = np.linspace(-size_x / 2, size_x / 2, divisions + 1)
    ys = np.linspace(-size_y / 2, size_y / 2, divisions + 1)
    X, Y = np.meshgrid(xs, ys)
    vertices = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    n = divisions + 1
    faces = []
    for r in range(divisions):
        for c in range(divisions):
            a, b, d, e = r * n + c, r * n + c + 1, (r + 1) * n + c, (r + 1) * n + c + 1
            faces += [[a, b, e], [a, e, d]]
    return trimesh.Trimesh(vertices, np.array(faces), process=False)


def obj(name, mesh, poses, instance_id, semantic=1, color=(0.8, 0.8, 0.8), smooth=False, frames=None) -> SceneObject:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim == 2:
        poses = np.repeat(poses[None], frames or 1, axis=0)
    return SceneObject(name, mesh, poses, instance_id, semantic, Material(name, base_color=color), smooth=smooth)


def scene(objects, cam, lights=(), n_classes=4, background=(0.05, 0.05, 0.08)) -> Scene:
    return Scene(
        index=0,
        seed=0,
        fps=10.0,
        frames=cam.poses.shape[0],
        objects=list(objects),
        cameras=[cam],
        lights=list(lights),
        class_names=["background"] + [f"c{k}" for k in range(1, n_classes)],
        background_color=background,
    )


def pixel_centres(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) arrays u = j + 0.5 and v = i + 0.5."""
    return np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)


def camera_rays(cam: Camera) -> np.ndarray:
    """(H, W, 3) camera-frame rays K^-1 [u, v, 1]."""
    u, v = pixel_centres(cam.width, cam.height)
    return np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(cam.K).T


def render(sc: Scene, modalities) -> list[dict[str, np.ndarray]]:
    return RaycastRenderer().render(sc, 0, set(modalities))


# ----------------------------------------------------------------------------- contract


def test_contract_keys_shapes_dtypes():
    cam = camera(64, 48, np.repeat(np.eye(4)[None], 3, axis=0))
    sc = scene([obj("wall", quad(20.0), pose_matrix([0, 0, 3]), 1, frames=3)], cam, [Light("sun")])
    frames = render(sc, MODALITIES)
    assert len(frames) == 3
    expected = {
        "rgb": ((48, 64, 3), np.float32),
        "depth": ((48, 64), np.float32),
        "normals": ((48, 64, 3), np.float32),
        "instance": ((48, 64), np.uint32),
        "semantic": ((48, 64), np.uint32),
        "flow_fw": ((48, 64, 2), np.float32),
        "flow_fw_valid": ((48, 64), np.bool_),
        "flow_bw": ((48, 64, 2), np.float32),
        "flow_bw_valid": ((48, 64), np.bool_),
        "boundary": ((48, 64), np.bool_),
    }
    for frame in frames:
        assert set(frame) == set(expected)
        for key, (shape, dtype) in expected.items():
            assert frame[key].shape == shape, key
            assert frame[key].dtype == dtype, key

    only = render(sc, {"flow_fw"})
    assert all(set(fr) == {"flow_fw", "flow_fw_valid"} for fr in only)
    assert all(set(fr) == {"depth"} for fr in render(sc, {"depth"}))
    with pytest.raises(ValueError):
        render(sc, {"depth", "albedo"})


def test_empty_scene_is_background():
    cam = camera(32, 24, np.repeat(np.eye(4)[None], 2, axis=0))
    sc = scene([], cam, background=(0.1, 0.2, 0.3))
    frames = render(sc, MODALITIES)
    for fr in frames:
        assert np.all(np.isinf(fr["depth"]))
        assert not fr["instance"].any() and not fr["flow_fw_valid"].any() and not fr["boundary"].any()
        np.testing.assert_allclose(fr["rgb"], np.broadcast_to(np.float32([0.1, 0.2, 0.3]), (24, 32, 3)))


def test_flow_fw_needs_only_frames_f_and_f_plus_1(monkeypatch):
    built = []
    original = raycast._FrameGeometry

    def spy(sc, frame, pool=None):
        built.append(frame)
        return original(sc, frame, pool)

    monkeypatch.setattr(raycast, "_FrameGeometry", spy)
    cam = camera(32, 24, np.repeat(np.eye(4)[None], 4, axis=0))
    poses = np.stack([pose_matrix([0.01 * k, 0, 3]) for k in range(4)])
    sc = scene([obj("wall", quad(20.0), poses, 1)], cam)
    render(sc, {"flow_fw"})
    assert built == [0, 1, 2, 3]  # each frame built once, shared between f and f+1

    built.clear()  # a static scene (only the camera moves) shares one build across frames
    cam = camera(32, 24, np.stack([pose_matrix([0.01 * k, 0, 0]) for k in range(4)]))
    render(scene([obj("wall", quad(20.0), pose_matrix([0, 0, 3]), 1, frames=4)], cam), MODALITIES)
    assert built == [0]


# ----------------------------------------------------------------------------- depth


def test_depth_fronto_parallel_plane():
    Z = 3.7
    cam = camera(80, 60, np.eye(4))
    sc = scene([obj("wall", quad(40.0), pose_matrix([0.3, -0.2, Z]), 1)], cam)
    depth = render(sc, {"depth"})[0]["depth"]
    np.testing.assert_allclose(depth, Z, rtol=1e-5, atol=0)


def tilted_plane_setup():
    rot = Rotation.from_euler("yx", [35.0, -20.0], degrees=True)
    p0 = np.array([0.4, 0.1, 0.2])
    cam_pose = look_at([0.5, -4.0, 1.2], [0.3, 0.2, 0.1])  # rotated camera, world z up
    cam = camera(96, 72, cam_pose, f=90.0, cx=45.3, cy=37.9)
    plane = obj("tilted", quad(60.0, divisions=3), pose_matrix(p0, rot), 5, semantic=2)
    n_world = rot.apply([0.0, 0.0, 1.0])
    return scene([plane], cam), cam, p0, n_world


def test_depth_tilted_plane_with_rotated_camera():
    sc, cam, p0, n_world = tilted_plane_setup()
    depth = render(sc, {"depth"})[0]["depth"]
    R, C = cam.poses[0][:3, :3], cam.poses[0][:3, 3]
    d_world = camera_rays(cam) @ R.T
    t = (n_world @ (p0 - C)) / (d_world @ n_world)  # camera-frame z, since rays have z = 1
    rot = Rotation.from_euler("yx", [35.0, -20.0], degrees=True)
    local = rot.inv().apply((C + t[..., None] * d_world - p0).reshape(-1, 3)).reshape(t.shape + (3,))
    extent = np.abs(local[..., :2]).max(axis=-1)  # the quad is 60 m x 60 m
    hit = (t > 0) & (extent < 29.5)
    miss = (t <= 0) | (extent > 30.5)
    assert hit.mean() > 0.5 and miss.any()
    np.testing.assert_allclose(depth[hit], t[hit], rtol=1e-5, atol=0)
    assert np.all(np.isinf(depth[miss]))


def test_depth_exact_far_from_world_origin():
    """Float32 alone resolves ~0.5 mm at 8 km from the origin; the float64 refinement must not care."""
    offset = np.array([8000.0, -5000.0, 300.0])
    cam_pose = look_at(offset, offset + [1.0, 0.3, -0.2])
    cam = camera(80, 60, cam_pose, f=90.0)
    n_cam = np.array([0.25, -0.35, -1.0]) / np.linalg.norm([0.25, -0.35, -1.0])  # tilted towards the camera
    rot, _ = Rotation.align_vectors([cam_pose[:3, :3] @ n_cam], [[0.0, 0.0, 1.0]])
    p0 = offset + 2.5 * cam_pose[:3, 2]
    sc = scene([obj("wall", quad(30.0, divisions=2), pose_matrix(p0, rot), 1)], cam)
    depth = render(sc, {"depth"})[0]["depth"]
    n_world = rot.apply([0.0, 0.0, 1.0])
    d_world = camera_rays(cam) @ cam_pose[:3, :3].T
    t = (n_world @ (p0 - offset)) / (d_world @ n_world)
    assert np.all(t > 0) and np.all(t < 8.0)  # the wall fills the view
    np.testing.assert_allclose(depth, t, rtol=1e-5, atol=0)


def test_depth_sphere_matches_analytic_intersection():
    r, c = 1.0, np.array([0.15, -0.1, 5.0])
    cam = camera(128, 96, np.eye(4), f=200.0)
    mesh = trimesh.creation.icosphere(subdivisions=7, radius=r)
    sc = scene([obj("ball", mesh, pose_matrix(c), 1, smooth=True)], cam)
    depth = render(sc, {"depth"})[0]["depth"].astype(np.float64)

    d = camera_rays(cam)  # camera == world here
    dd = np.einsum("hwk,hwk->hw", d, d)
    dc = d @ c
    disc = dc**2 - dd * (c @ c - r * r)
    t = (dc - np.sqrt(np.clip(disc, 0, None))) / dd
    X = t[..., None] * d
    cos_incidence = -np.einsum("hwk,hwk->hw", (X - c) / r, d / np.sqrt(dd)[..., None])
    core = (disc > 0) & (cos_incidence > 0.5)  # away from grazing silhouette rays
    assert core.sum() > 1500
    np.testing.assert_allclose(depth[core], t[core], rtol=1e-5, atol=0)
    # silhouette: analytic misses with margin are background, analytic hits with margin are hits
    assert np.all(np.isinf(depth[disc < -0.05 * dd]))
    assert np.all(np.isfinite(depth[disc > 0.05 * dd]))


# ----------------------------------------------------------------------------- normals, ids, rgb


def test_normals_of_tilted_plane_are_analytic():
    sc, cam, _, n_world = tilted_plane_setup()
    normals = render(sc, {"normals", "depth"})[0]
    R = cam.poses[0][:3, :3]
    n_cam = R.T @ n_world
    rays = camera_rays(cam)
    hit = np.isfinite(normals["depth"])
    expected = np.where((rays @ n_cam)[..., None] > 0, -n_cam, n_cam)  # facing the camera
    np.testing.assert_allclose(normals["normals"][hit], expected[hit], atol=1e-6, rtol=0)
    assert np.all(normals["normals"][~hit] == 0)
    np.testing.assert_allclose(np.linalg.norm(normals["normals"][hit], axis=-1), 1.0, atol=1e-6)


def test_smooth_normals_interpolate_towards_the_sphere_normal():
    r, c = 1.0, np.array([0.0, 0.0, 4.0])
    cam = camera(96, 72, np.eye(4), f=150.0)
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=r)
    errors = {}
    for smooth in (True, False):
        sc = scene([obj("ball", mesh, pose_matrix(c), 1, smooth=smooth)], cam)
        fr = render(sc, {"normals", "depth"})[0]
        hit = np.isfinite(fr["depth"])
        X = np.where(hit[..., None], fr["depth"][..., None].astype(np.float64), 0.0) * camera_rays(cam)
        analytic = (X - c) / np.linalg.norm(X - c, axis=-1, keepdims=True)
        errors[smooth] = np.linalg.norm(fr["normals"][hit] - analytic[hit], axis=-1)
    assert errors[True].max() < 0.01  # interpolation of exact vertex normals
    assert errors[False].mean() > 2 * errors[True].mean()  # faceted normals are visibly worse


def test_instance_and_semantic_ids():
    cam = camera(80, 60, np.eye(4))
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    objects = [
        obj("floor", quad(3.0, 2.0), pose_matrix([0.0, 0.0, 6.0]), 1, semantic=1),
        obj("left", box, pose_matrix([-1.0, 0.0, 4.0]), 7, semantic=2),
        obj("right", box, pose_matrix([1.0, 0.0, 4.0], Rotation.from_euler("z", 30, degrees=True)), 3, semantic=3),
    ]
    fr = render(scene(objects, cam), {"instance", "semantic"})[0]
    f_, cx, cy = 100.0, 40.0, 30.0

    def at(x, y, z):  # pixel of a world (== camera) point
        return int(cy + f_ * y / z), int(cx + f_ * x / z)

    assert fr["instance"][at(-1.0, 0.0, 3.5)] == 7 and fr["semantic"][at(-1.0, 0.0, 3.5)] == 2
    assert fr["instance"][at(1.0, 0.0, 3.5)] == 3 and fr["semantic"][at(1.0, 0.0, 3.5)] == 3
    assert fr["instance"][at(0.0, 0.8, 6.0)] == 1 and fr["semantic"][at(0.0, 0.8, 6.0)] == 1
    assert fr["instance"][0, 0] == 0 and fr["semantic"][0, 0] == 0  # floor spans |x| < 1.5 m: corner is sky
    assert set(np.unique(fr["instance"])) == {0, 1, 3, 7}


def test_rgb_lambert_preview():
    cam = camera(40, 30, np.eye(4))
    wall = obj("wall", quad(0.4), pose_matrix([0, 0, 2.0]), 1, color=(0.4, 0.2, 0.6))
    centre = (15, 20)
    cases = [
        ([Light("sun", direction=(0.0, 0.0, 1.0), power=3.0)], 1.25),  # head-on, full strength
        ([Light("sun", direction=(np.sin(np.pi / 3), 0.0, np.cos(np.pi / 3)), power=3.0)], 0.75),  # 60 degrees
        ([Light("sun", direction=(0.0, 0.0, 1.0), power=1.5)], 0.75),  # half power
        ([Light("sun", direction=(0.0, 0.0, -1.0), power=3.0)], 0.25),  # from behind: ambient only
        ([], 0.25),
    ]
    for lights, factor in cases:
        rgb = render(scene([wall], cam, lights, background=(0.1, 0.2, 0.3)), {"rgb"})[0]["rgb"]
        np.testing.assert_allclose(rgb[centre], np.clip(np.array([0.4, 0.2, 0.6]) * factor, 0, 1), atol=1e-6)
        np.testing.assert_allclose(rgb[0, 0], [0.1, 0.2, 0.3], atol=1e-7)  # wall spans 20 px: corner is background


# ----------------------------------------------------------------------------- boundary


def test_boundary_is_silhouette_of_box_on_plane():
    W, H = 80, 60
    cam = camera(W, H, np.eye(4))
    objects = [
        obj("plane", quad(30.0), pose_matrix([0, 0, 5.0]), 1),
        obj("box", trimesh.creation.box(extents=(1.0, 1.0, 1.0)), pose_matrix([0, 0, 3.0]), 2),
    ]
    boundary = render(scene(objects, cam), {"boundary"})[0]["boundary"]
    # front face z = 2.5, |x|,|y| <= 0.5 -> u in [20, 60], v in [10, 50]; the sides hide behind it
    u, v = pixel_centres(W, H)
    inside = (u > 20) & (u < 60) & (v > 10) & (v < 50)
    expected = np.zeros_like(inside)
    for axis in (0, 1):
        a = [slice(None)] * 2
        b = [slice(None)] * 2
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        edge = inside[tuple(a)] != inside[tuple(b)]
        expected[tuple(a)] |= edge
        expected[tuple(b)] |= edge
    assert expected.sum() == (2 * 40 + 2 * 38) + 4 * 40  # inner ring + outer ring (no outer corners)
    np.testing.assert_array_equal(boundary, expected)


def test_boundary_depth_jump_within_one_instance():
    W, H = 80, 60
    cam = camera(W, H, np.eye(4))
    step = trimesh.util.concatenate(
        [
            quad(20.0).apply_translation([-10.0, 0.0, 2.0]),  # x < 0 at z = 2
            quad(20.0).apply_translation([10.0, 0.0, 3.0]),  # x > 0 at z = 3 (relative jump 0.5)
        ]
    )
    sc = scene([obj("step", step, np.eye(4), 1)], cam)
    u, _ = pixel_centres(W, H)
    seam = (u == 39.5) | (u == 40.5)
    np.testing.assert_array_equal(RaycastRenderer().render(sc, 0, {"boundary"})[0]["boundary"], seam)
    assert not RaycastRenderer(boundary_depth_jump=0.6).render(sc, 0, {"boundary"})[0]["boundary"].any()

    # a smooth tilted plane has small per-pixel depth changes: no boundary at all
    tilted = obj("t", quad(40.0), pose_matrix([0, 0, 4.0], Rotation.from_euler("y", 30, degrees=True)), 1)
    assert not RaycastRenderer().render(scene([tilted], cam), 0, {"boundary"})[0]["boundary"].any()


# ----------------------------------------------------------------------------- flow


@pytest.mark.parametrize(
    "divisions, origin", [(1, (0.0, 0.0, 0.0)), (7, (0.0, 0.0, 0.0)), (3, (6000.0, -4000.0, 250.0))]
)
def test_flow_closed_form_translating_camera(divisions, origin):
    W, H, f, Z, Vx, n = 80, 60, 100.0, 2.3, 0.037, 4
    origin = np.asarray(origin)
    poses = np.stack([pose_matrix(origin + [Vx * k, 0.0, 0.0]) for k in range(n)])
    cam = camera(W, H, poses, f=f)
    sc = scene([obj("wall", quad(40.0, divisions=divisions), pose_matrix(origin + [0.1, 0, Z]), 1, frames=n)], cam)
    frames = render(sc, {"flow_fw", "flow_bw"})
    u, _ = pixel_centres(W, H)
    du = -f * Vx / Z
    for k, fr in enumerate(frames):
        for key, sign, exists in (("flow_fw", 1.0, k + 1 < n), ("flow_bw", -1.0, k > 0)):
            flow, valid = fr[key], fr[key + "_valid"]
            target = u + sign * du
            expected_valid = (target >= 0) & (target < W) if exists else np.zeros_like(u, dtype=bool)
            np.testing.assert_array_equal(valid, expected_valid, err_msg=f"{key} frame {k}")
            np.testing.assert_allclose(flow[valid][:, 0], sign * du, atol=1e-4, rtol=0)
            np.testing.assert_allclose(flow[valid][:, 1], 0.0, atol=1e-4, rtol=0)
            assert np.all(flow[~valid] == 0)


BOX_EXTENTS = np.array([1.0, 0.8, 0.6])


def moving_box_scene(n=3):
    """A box translating and tumbling above a turning floor, seen by a camera that moves and turns."""
    box = trimesh.creation.box(extents=BOX_EXTENTS)
    axis = np.array([0.3, 0.5, 1.0]) / np.linalg.norm([0.3, 0.5, 1.0])
    box_poses = np.stack(
        [
            pose_matrix([0.2 * k, -0.1 * k, 0.8 + 0.05 * k], Rotation.from_rotvec(axis * np.radians(25.0 * k)))
            for k in range(n)
        ]
    )  # half-diagonal 0.71 m < 0.8 m: always above the floor, so the floor never hides it
    floor_poses = np.stack([pose_matrix([0, 0, 0], Rotation.from_euler("z", 2.0 * k, degrees=True)) for k in range(n)])
    cam_poses = np.stack(
        [look_at([4.0 - 0.3 * k, -3.0 + 0.2 * k, 2.5 + 0.1 * k], [0.1 * k, 0.0, 0.5]) for k in range(n)]
    )
    cam = camera(120, 90, cam_poses, f=110.0, cx=61.7, cy=43.2)
    objects = [
        obj("floor", quad(8.0, divisions=4), floor_poses, 1, semantic=1),
        obj("box", box, box_poses, 2, semantic=2),
    ]
    return scene(objects, cam), cam, box_poses, floor_poses


def ray_box(origin, directions, box_pose):
    """Slab test against the oriented box: (t_enter, t_exit) per ray, in units of |direction|."""
    inv = np.linalg.inv(box_pose)
    o = inv[:3, :3] @ origin + inv[:3, 3]
    d = directions @ inv[:3, :3].T
    half = BOX_EXTENTS / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - o) / d, (half - o) / d
    return np.minimum(t1, t2).max(axis=1), np.maximum(t1, t2).min(axis=1)


def test_flow_general_motion_matches_independent_reprojection():
    n = 3
    sc, cam, box_poses, floor_poses = moving_box_scene(n)
    frames = render(sc, {"flow_fw", "flow_bw", "depth", "instance"})
    object_poses = {1: floor_poses, 2: box_poses}
    rays = camera_rays(cam)
    u, v = pixel_centres(cam.width, cam.height)
    checked = {1: 0, 2: 0}
    hidden_seen = {1: 0, 2: 0}
    for k, fr in enumerate(frames):
        Tc = cam.poses[k]
        z = np.where(np.isfinite(fr["depth"]), fr["depth"], 0.0).astype(np.float64)
        X = Tc[:3, 3] + (z[..., None] * rays) @ Tc[:3, :3].T
        for key, g in (("flow_fw", k + 1), ("flow_bw", k - 1)):
            flow, valid = fr[key], fr[key + "_valid"]
            if not 0 <= g < n:
                assert not valid.any() and not flow.any()
                continue
            C_g = cam.poses[g][:3, 3]
            for iid, poses in object_poses.items():
                on = fr["instance"] == iid
                local = X[on] @ np.linalg.inv(poses[k])[:3, :3].T + np.linalg.inv(poses[k])[:3, 3]
                Xg = local @ poses[g][:3, :3].T + poses[g][:3, 3]
                world_to_cam = np.linalg.inv(cam.poses[g])
                xc = Xg @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
                proj = xc @ cam.K.T
                uv = proj[:, :2] / proj[:, 2:3]
                expected = np.stack([uv[:, 0] - u[on], uv[:, 1] - v[on]], axis=1)
                ok = valid[on]
                np.testing.assert_allclose(flow[on][ok], expected[ok], atol=1e-3, rtol=0)
                assert np.all(flow[on][~ok] == 0)

                # independent visibility model at frame g
                inside = (xc[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width)
                inside &= (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
                border = np.minimum.reduce([uv[:, 0], cam.width - uv[:, 0], uv[:, 1], cam.height - uv[:, 1]])
                unsure = np.abs(border) < 1e-6
                if iid == 1:  # the floor can only be hidden by the box: slab test along C_g -> X'
                    t_in, t_out = ray_box(C_g, Xg - C_g, box_poses[g])
                    hidden = (t_in < t_out) & (t_out > 0) & (t_in < 1.0 - 1e-5)
                    unsure |= np.abs(t_out - t_in) < 1e-6  # grazing an edge of the box
                else:  # convex box above the floor: visible iff its face turned towards the camera
                    q = np.abs(local) / (BOX_EXTENTS / 2)
                    axis = q.argmax(axis=1)
                    normal_local = np.zeros_like(local)
                    normal_local[np.arange(len(local)), axis] = np.sign(local[np.arange(len(local)), axis])
                    facing = np.einsum("ij,ij->i", normal_local @ poses[g][:3, :3].T, Xg - C_g)
                    hidden = facing > 0
                    unsure |= (np.abs(facing) < 1e-6) | (np.sort(q, axis=1)[:, 1] > 1 - 1e-6)  # on an edge
                expected_valid = inside & ~hidden
                assert unsure.mean() < 0.01
                np.testing.assert_array_equal(ok[~unsure], expected_valid[~unsure], err_msg=f"{key} {k} {iid}")
                checked[iid] += ok.sum()
                hidden_seen[iid] += np.sum(inside & hidden)
    assert checked[1] > 2000 and checked[2] > 500
    assert hidden_seen[1] > 50 and hidden_seen[2] > 50  # the scene really exercises both occlusions


def test_flow_invalid_where_occluded_in_next_frame():
    W, H, f = 80, 60, 100.0
    n = 2
    cam = camera(W, H, np.repeat(np.eye(4)[None], n, axis=0), f=f)
    occluder_x = [-0.3, 0.0]  # moves 0.3 m right at z = 1.5 -> 20 px
    objects = [
        obj("back", quad(20.0), pose_matrix([0, 0, 3.0]), 1, frames=n),
        obj("occluder", quad(0.6), np.stack([pose_matrix([x, 0.0, 1.5]) for x in occluder_x]), 2),
    ]
    fr = render(scene(objects, cam), {"flow_fw", "instance"})[0]
    u, v = pixel_centres(W, H)

    def covered(x):  # pixels whose centre sees the occluder at centre x (0.3 m half size at z = 1.5)
        return (np.abs((u - 40) * 1.5 / f - x) < 0.3) & (np.abs((v - 30) * 1.5 / f) < 0.3)

    back = fr["instance"] == 1
    np.testing.assert_array_equal(back, ~covered(occluder_x[0]))
    # a static background point keeps its pixel: invalid exactly where the occluder will cover it
    np.testing.assert_array_equal(fr["flow_fw_valid"][back], ~covered(occluder_x[1])[back])
    assert (back & covered(occluder_x[1])).sum() == 20 * 40
    np.testing.assert_allclose(fr["flow_fw"][back & fr["flow_fw_valid"]], 0.0, atol=1e-4)
    # the occluder itself is visible in frame 1 and moved 0.3 * f / 1.5 = 20 px right
    occ = fr["instance"] == 2
    assert fr["flow_fw_valid"][occ].all()
    np.testing.assert_allclose(fr["flow_fw"][occ], np.broadcast_to([20.0, 0.0], (occ.sum(), 2)), atol=1e-4)


def test_flow_invalid_when_point_leaves_image_or_goes_behind_camera():
    W, H, f = 64, 48, 100.0
    cam = camera(W, H, np.repeat(np.eye(4)[None], 2, axis=0), f=f)
    # a small card flies far to the right: every pixel of it leaves the image
    card = obj("card", quad(0.4), np.stack([pose_matrix([0, 0, 2.0]), pose_matrix([5.0, 0, 2.0])]), 1)
    fr = render(scene([card], cam), {"flow_fw", "instance"})[0]
    assert (fr["instance"] == 1).sum() > 100
    assert not fr["flow_fw_valid"].any() and not fr["flow_fw"].any()
    # the card jumps behind the camera (and would project inside the image by the pinhole formula)
    card = obj("card", quad(0.4), np.stack([pose_matrix([0, 0, 2.0]), pose_matrix([0, 0, -2.0])]), 1)
    fr = render(scene([card], cam), {"flow_fw", "instance"})[0]
    assert (fr["instance"] == 1).sum() > 100
    assert not fr["flow_fw_valid"].any()


def test_flow_on_a_2_km_plane_where_float32_alone_would_self_occlude():
    """A tilted 4 km plane seen from 0.3 m above it, 1.5 km from the origin, camera sliding 1 cm.

    Float32 (Embree's precision) puts every X' about 1e-4 in front of itself, ten times the
    occlusion tolerance, so a float32-only test would mark the whole plane occluded; the float64
    ray parameter of the face Embree finds keeps it visible wherever it projects into the image."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    W, H, f = 80, 60, 60.0
    ground = quad(4000.0)
    P = pose_matrix([0.0, 0.0, 0.0], Rotation.from_euler("xyz", [3.0, -4.0, 20.0], degrees=True))
    R, normal = P[:3, :3], P[:3, 2]
    eye, target, step = R @ [-1500.0, 1500.0, 0.3], R @ [-1500.0, 1503.0, 0.0], R @ [0.01, 0.0, 0.0]
    cam = camera(W, H, np.stack([look_at(eye + k * step, target + k * step, up=normal) for k in range(2)]), f=f)
    fr = render(scene([obj("ground", ground, P, 1, frames=2)], cam), {"depth", "flow_fw"})[0]

    d = camera_rays(cam) @ cam.poses[0][:3, :3].T
    t = (normal @ (P[:3, 3] - eye)) / (d @ normal)  # camera z (rays have z = 1)
    hit = t > 0
    assert hit.mean() > 0.5
    np.testing.assert_allclose(fr["depth"][hit], t[hit], rtol=1e-5, atol=0)
    X = eye + t[..., None] * d
    xc = (X - cam.poses[1][:3, 3]) @ cam.poses[1][:3, :3]  # the plane is static: X' = X
    uv = (xc @ cam.K.T)[..., :2] / (xc @ cam.K.T)[..., 2:3]
    u, v = pixel_centres(W, H)
    inside = hit & (uv[..., 0] >= 0) & (uv[..., 0] < W) & (uv[..., 1] >= 0) & (uv[..., 1] < H)
    np.testing.assert_array_equal(fr["flow_fw_valid"], inside)
    np.testing.assert_allclose(fr["flow_fw"][inside], (uv - np.stack([u, v], -1))[inside], atol=1e-3, rtol=0)

    # the premise: Embree alone, in float32, meets the plane before X' on most of these rays
    embree = rtcore_scene.EmbreeScene()
    TriangleMesh(embree, (np.asarray(ground.vertices) @ R.T).astype(np.float32), np.asarray(ground.faces, np.int32))
    C1 = cam.poses[1][:3, 3]
    t32 = embree.run(
        np.tile(C1.astype(np.float32), (inside.sum(), 1)), (X[inside] - C1).astype(np.float32), query="DISTANCE"
    )
    assert np.mean(t32 < 1.0 - 1e-5) > 0.9


def test_motion_of_an_unmoved_object_is_exactly_the_identity():
    from worldgen.renderers.common import motion_transforms, still_objects

    rot = Rotation.from_euler("zyx", [31.0, 17.0, -9.0], degrees=True)
    a, b = pose_matrix([0.05, 0.02, 0.2], rot), pose_matrix([0.35, -0.1, 0.2], rot)
    poses_f, poses_g = np.stack([a, a, a]), np.stack([a, b, a.copy()])
    assert not np.array_equal(a @ np.linalg.inv(a), np.eye(4))  # what the general formula gives
    np.testing.assert_array_equal(still_objects(poses_f, poses_g), [True, False, True])
    motions = motion_transforms(poses_f, poses_g)
    np.testing.assert_array_equal(motions[[0, 2]], np.stack([np.eye(4)] * 2))
    np.testing.assert_allclose(motions[1] @ a, b, atol=1e-12)


def test_blocks_and_threads_do_not_change_a_byte(monkeypatch):
    sc, *_ = moving_box_scene(3)
    reference = RaycastRenderer().render(sc, 0, set(MODALITIES))
    monkeypatch.setattr(raycast, "_CHUNK", 777)  # blocks that split rows, a short last block
    for threads in (1, 3):
        again = RaycastRenderer(threads=threads).render(sc, 0, set(MODALITIES))
        for a, b in zip(reference, again):
            assert a.keys() == b.keys()
            for key in a:
                assert a[key].dtype == b[key].dtype and a[key].tobytes() == b[key].tobytes(), (threads, key)


def test_chunked_threaded_casting_is_exact_too(monkeypatch):
    """Large images are cast in chunks, on a thread pool with threads > 1; force that path on small images."""
    monkeypatch.setattr(raycast, "_CHUNK", 1000)
    monkeypatch.setattr(raycast.RaycastRenderer.__init__, "__defaults__", (0.05, 3, "none"))
    test_depth_tilted_plane_with_rotated_camera()
    test_normals_of_tilted_plane_are_analytic()
    test_flow_general_motion_matches_independent_reprojection()
    test_flow_invalid_where_occluded_in_next_frame()


# ----------------------------------------------------------------------------- per-frame visibility


def _card(name, iid, poses, visible, size=(0.41, 0.41), parent=None, centre=(0.0, 0.0)):
    mesh = quad(*size)
    mesh.apply_translation([centre[0], centre[1], 0.0])
    o = obj(name, mesh, poses, iid)
    o.visible, o.parent = np.asarray(visible, dtype=bool), parent
    o.__post_init__()
    return o


def _track(steps):
    return np.stack([pose_matrix([x, y, 2.0]) for x, y in steps])


def test_visible_must_be_one_bool_per_frame():
    with pytest.raises(ValueError, match="visible must be a bool array of shape"):
        _card("c", 2, _track([(0, 0)] * 3), [True, False])
    with pytest.raises(ValueError, match="visible"):
        o = obj("c", quad(1.0), pose_matrix([0, 0, 2]), 2, frames=2)
        o.visible = np.array([1, 0])
        o.__post_init__()


def test_invisible_object_is_neither_hit_nor_an_occluder():
    """A card at z = 2 shown only at frame 1, before a wall at z = 3 (camera at the origin, f = 100)."""
    cam = camera(64, 48, np.repeat(np.eye(4)[None], 3, axis=0))
    wall = obj("wall", quad(20.0), pose_matrix([0, 0, 3]), 1, frames=3)
    card = _card("card", 2, _track([(0.0, 0.0), (0.013, 0.0), (0.026, 0.0)]), [False, True, False])
    out = render(scene([wall, card], cam), MODALITIES)
    u, v = pixel_centres(64, 48)
    footprint = (np.abs((u - 32) * 2 / 100 - 0.013) < 0.205) & (np.abs((v - 24) * 2 / 100) < 0.205)
    for k in (0, 2):
        np.testing.assert_allclose(out[k]["depth"], 3.0, rtol=1e-12)
        assert set(np.unique(out[k]["instance"])) == {1}
    np.testing.assert_allclose(out[1]["depth"][footprint], 2.0, rtol=1e-12)
    assert (out[1]["instance"] == 2).sum() == footprint.sum()
    # the wall point behind the card's place at frame 1 is hidden there; everything else is still
    assert not out[0]["flow_fw_valid"][footprint].any() and out[0]["flow_fw_valid"][~footprint].all()
    assert not out[2]["flow_bw_valid"][footprint].any() and out[2]["flow_bw_valid"][~footprint].all()
    # the card is gone at frames 0 and 2 and nothing lies where its points would be: no flow either way
    assert not out[1]["flow_fw_valid"][footprint].any() and not out[1]["flow_bw_valid"][footprint].any()


def test_a_gone_point_is_valid_only_where_another_surface_takes_its_place():
    """Card a (frame 0) and card b (frames 1, 2) are the same surface moving +1.3 cm/frame; no parent link."""
    cam = camera(64, 48, np.repeat(np.eye(4)[None], 3, axis=0))
    wall = obj("wall", quad(20.0), pose_matrix([0, 0, 3]), 1, frames=3)
    track = _track([(0.0, 0.0), (0.013, 0.0), (0.026, 0.0)])
    a = _card("a", 2, track, [True, False, False])
    b = _card("b", 3, track, [False, True, True])
    out = render(scene([wall, a, b], cam), {"instance", "flow_fw", "flow_bw"})
    on_a, on_b = out[0]["instance"] == 2, out[1]["instance"] == 3
    assert on_a.sum() > 100 and out[0]["flow_fw_valid"][on_a].all()
    np.testing.assert_allclose(out[0]["flow_fw"][on_a], np.broadcast_to([0.65, 0.0], (on_a.sum(), 2)), atol=1e-5)
    assert out[1]["flow_bw_valid"][on_b].all()
    np.testing.assert_allclose(out[1]["flow_bw"][on_b], np.broadcast_to([-0.65, 0.0], (on_b.sum(), 2)), atol=1e-5)


def test_a_broken_objects_points_move_with_the_fragment_that_holds_them():
    """Card p (frame 0) splits into halves l (x < 0) and r (x > 0) that tile it; at frame 1 l moves -2 cm in
    x and r +2 cm in y: flow of p's pixels is -1 px in u on its left half and +1 px in v on its right half."""
    cam = camera(64, 48, np.repeat(np.eye(4)[None], 2, axis=0))
    wall = obj("wall", quad(20.0), pose_matrix([0, 0, 3]), 1, frames=2)
    p = _card("p", 2, _track([(0, 0), (0, 0)]), [True, False], size=(0.4, 0.4))
    left = _card("p/l", 3, _track([(0, 0), (-0.02, 0)]), [False, True], size=(0.2, 0.4), parent="p", centre=(-0.1, 0.0))
    right = _card("p/r", 4, _track([(0, 0), (0, 0.02)]), [False, True], size=(0.2, 0.4), parent="p", centre=(0.1, 0.0))
    out = render(scene([wall, p, left, right], cam), {"instance", "depth", "flow_fw", "flow_bw"})
    u, _ = pixel_centres(64, 48)
    on_p = out[0]["instance"] == 2
    assert on_p.sum() > 100 and out[0]["flow_fw_valid"][on_p].all()
    lhs, rhs = on_p & (u < 32), on_p & (u > 32)
    np.testing.assert_allclose(out[0]["flow_fw"][lhs], np.broadcast_to([-1.0, 0.0], (lhs.sum(), 2)), atol=1e-5)
    np.testing.assert_allclose(out[0]["flow_fw"][rhs], np.broadcast_to([0.0, 1.0], (rhs.sum(), 2)), atol=1e-5)
    # backward: each half's pixels land on the intact card (which is at their rest place at frame 0)
    for iid, expect in ((3, [1.0, 0.0]), (4, [0.0, -1.0])):
        m = out[1]["instance"] == iid
        assert m.sum() > 50 and out[1]["flow_bw_valid"][m].all()
        np.testing.assert_allclose(out[1]["flow_bw"][m], np.broadcast_to(expect, (m.sum(), 2)), atol=1e-5)
    # the intact card is gone at frame 1: its id is nowhere, the halves are
    assert not (out[1]["instance"] == 2).any()
