"""Lens and sensor effects against the analytic Brown-Conrady mapping (written out here, independent of OpenCV)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from worldgen.renderers.raycast import RaycastRenderer
from worldgen.scene import Camera, Material, Scene, SceneObject
from worldgen.sensors import noise
from worldgen.sensors.lens import LensMapping, pixel_grid
from worldgen.spec.sensors import LensSpec

W, H = 96, 72
K = np.array([[80.0, 0, W / 2], [0, 80.0, H / 2], [0, 0, 1]])
BARREL = LensSpec(k1=-0.3, k2=0.08, p1=0.002, p2=-0.003)
PINCUSHION = LensSpec(k1=0.25, k2=0.02, k3=0.01, p1=-0.002)


def distort_ref(p, lens: LensSpec, K=K):
    """Brown-Conrady (OpenCV's order k1 k2 p1 p2 k3) on pixel coordinates (..., 2)."""
    x, y = (p[..., 0] - K[0, 2]) / K[0, 0], (p[..., 1] - K[1, 2]) / K[1, 1]
    r2 = x * x + y * y
    radial = 1 + lens.k1 * r2 + lens.k2 * r2**2 + lens.k3 * r2**3
    xd = x * radial + 2 * lens.p1 * x * y + lens.p2 * (r2 + 2 * x * x)
    yd = y * radial + lens.p1 * (r2 + 2 * y * y) + 2 * lens.p2 * x * y
    return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], -1)


def undistort_ref(pd, lens: LensSpec, K=K):
    """Invert :func:`distort_ref` by Newton's method with a finite-difference Jacobian."""
    p = np.array(pd, dtype=np.float64)
    for _ in range(30):
        r = distort_ref(p, lens, K) - pd
        h = 1e-6
        jx = (distort_ref(p + [h, 0], lens, K) - distort_ref(p - [h, 0], lens, K)) / (2 * h)
        jy = (distort_ref(p + [0, h], lens, K) - distort_ref(p - [0, h], lens, K)) / (2 * h)
        det = jx[..., 0] * jy[..., 1] - jy[..., 0] * jx[..., 1]
        p = p - np.stack(
            [
                (jy[..., 1] * r[..., 0] - jy[..., 0] * r[..., 1]) / det,
                (-jx[..., 1] * r[..., 0] + jx[..., 0] * r[..., 1]) / det,
            ],
            -1,
        )
    assert np.abs(distort_ref(p, lens, K) - pd).max() < 1e-9
    return p


def padded_pinhole_coords(m: LensMapping) -> np.ndarray:
    """Unpadded pinhole coordinates of every pixel centre of the padded render."""
    Wp, Hp, _ = m.render_size()
    return pixel_grid(Wp, Hp) - m.pad_lo


def checker(p, square=8.0):
    return ((np.floor(p[..., 0] / square) + np.floor(p[..., 1] / square)) % 2).astype(np.float32)


def edge_distance(p, square=8.0):
    q = np.mod(p, square)
    return np.minimum(q, square - q).min(-1)


@pytest.mark.parametrize("lens", [BARREL, PINCUSHION], ids=["barrel", "pincushion"])
def test_distorted_checkerboard_follows_the_analytic_mapping(lens):
    m = LensMapping(lens, K, W, H)
    board = checker(padded_pinhole_coords(m))
    out = m.rgb(np.repeat(board[..., None], 3, -1))
    assert out.shape == (H, W, 3)
    pu = undistort_ref(pixel_grid(W, H), lens)
    assert np.allclose(m.pinhole, pu, atol=1e-6)  # OpenCV's inverse = the analytic inverse
    if lens.k1 < 0:
        assert m.pad_lo.min() > 0  # barrel: the corners see beyond the pinhole image, so it was padded
    clear = edge_distance(pu) > 1.0  # bilinear footprint on one square
    assert clear.mean() > 0.5
    assert np.allclose(out[..., 1][clear], checker(pu)[clear], atol=1e-6)
    # the inner corners, found by OpenCV in the distorted image, sit at D(corner) of the analytic model
    img = (out[..., 1] * 255).astype(np.uint8)
    big = cv2.resize(img, None, fx=4, fy=4, interpolation=cv2.INTER_NEAREST)
    found, corners = cv2.findChessboardCornersSB(big, (5, 3), flags=cv2.CALIB_CB_EXHAUSTIVE)
    if found:  # detection is a bonus check; the exact colour test above is the contract
        pts = (corners.reshape(-1, 2) + 0.5) / 4  # back to image coordinates (pixel centres at +0.5)
        grid = np.stack(np.meshgrid(np.arange(-8, 21) * 8.0, np.arange(-8, 17) * 8.0), -1).reshape(-1, 2)
        expected = distort_ref(grid, lens)  # every corner of the board, distorted analytically
        d = np.linalg.norm(pts[:, None] - expected[None], axis=-1).min(1)
        assert np.median(d) < 0.08 and np.percentile(d, 80) < 0.15  # the detector's own error near borders


@pytest.mark.parametrize("lens", [BARREL, PINCUSHION], ids=["barrel", "pincushion"])
def test_flow_is_transformed_through_the_mapping_not_remapped(lens):
    m = LensMapping(lens, K, W, H)
    P = padded_pinhole_coords(m)
    A, b = np.array([[0.02, -0.01], [0.015, 0.01]]), np.array([3.0, -1.5])
    flow_u = (P - [W / 2, H / 2]) @ A.T + b  # a smooth (affine) pinhole flow field
    depth = np.full(P.shape[:2], 2.0, np.float32)
    arrays = {"depth": depth, "flow_fw": flow_u.astype(np.float32), "flow_fw_valid": np.ones(P.shape[:2], bool)}
    out = m.apply(arrays)
    pd = pixel_grid(W, H)
    pu = undistort_ref(pd, lens)
    target = distort_ref(pu + (pu - [W / 2, H / 2]) @ A.T + b, lens)
    inside = (target[..., 0] >= 0) & (target[..., 0] < W) & (target[..., 1] >= 0) & (target[..., 1] < H)
    assert np.array_equal(out["flow_fw_valid"], inside)
    err = np.abs(out["flow_fw"] - (target - pd))[inside]
    assert err.max() < 0.01  # cv2.remap's 1/32 px weights on a gradient of 0.02 px/px
    naive = m.continuous(arrays["flow_fw"], np.ones((H, W), bool))  # remapping the vectors is wrong
    assert np.abs(naive - (target - pd))[inside].max() > 0.3


def test_ids_and_masks_use_nearest_and_depth_never_blends_across_an_edge():
    m = LensMapping(BARREL, K, W, H)
    P = padded_pinhole_coords(m)
    left = P[..., 0] < 40.3
    inst = np.where(left, 7, 3).astype(np.uint32)
    depth = np.where(left, 1.0, 5.0).astype(np.float32)
    out = m.apply({"instance": inst, "depth": depth, "boundary": left})
    assert set(np.unique(out["instance"])) == {3, 7}
    assert set(np.unique(out["depth"])) <= {1.0, 5.0}
    pu = undistort_ref(pixel_grid(W, H), BARREL)
    ok = np.abs(pu[..., 0] - 40.3) > 0.6  # away from the edge nearest sampling is unambiguous
    assert np.array_equal(out["instance"][ok], np.where(pu[..., 0] < 40.3, 7, 3)[ok])
    assert np.array_equal(out["boundary"][ok], (pu[..., 0] < 40.3)[ok])


def test_depth_of_a_rendered_tilted_plane_matches_the_closed_form():
    lens = BARREL
    m = LensMapping(lens, K, W, H)
    Wp, Hp, Kp = m.render_size()
    n = np.array([0.3, -0.2, -1.0]) / np.linalg.norm([0.3, -0.2, -1.0])  # camera at the origin looking +z
    d = -2.0  # plane n . X = d through (0, 0, 2 / |n_z|)...
    mesh = trimesh.Trimesh(
        [[-20, -20, 0], [20, -20, 0], [20, 20, 0], [-20, 20, 0]], [[0, 1, 2], [0, 2, 3]], process=False
    )
    z_axis = n
    x_axis = np.cross([0, 1, 0], z_axis)
    x_axis /= np.linalg.norm(x_axis)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], 1)
    pose[:3, 3] = z_axis * d
    plane = SceneObject("plane", mesh, pose[None], 1, 1, Material("p"))
    cam = Camera("c", Wp, Hp, Kp, np.eye(4)[None])
    arrays = RaycastRenderer().render(
        Scene(0, 0, 1.0, 1, [plane], [cam], class_names=["bg", "p"]), 0, {"depth", "instance"}
    )[0]
    out = m.apply(arrays)
    pu = undistort_ref(pixel_grid(W, H), lens)
    rays = np.concatenate([(pu - K[:2, 2]) / [K[0, 0], K[1, 1]], np.ones((H, W, 1))], -1)
    z = d / (rays @ n)  # n . (z * ray) = d
    assert np.all(out["instance"] == 1)
    assert np.abs(out["depth"] / z - 1).max() < 2e-4  # bilinear on a plane's depth: 1/z is what is linear


def test_chromatic_aberration_and_vignetting():
    lens = LensSpec(chromatic_aberration=0.02, vignetting=0.7)
    m = LensMapping(lens, K, W, H)
    board = checker(padded_pinhole_coords(m))
    out = m.rgb(np.repeat(board[..., None], 3, -1))
    pd = pixel_grid(W, H)
    c = np.array([W / 2, H / 2])
    cos4 = (1.0 / (1.0 + (((pd - c) / 80.0) ** 2).sum(-1))) ** 2
    gain = 0.3 + 0.7 * cos4
    for k, s in ((0, 1.02), (1, 1.0), (2, 0.98)):  # red magnified, blue shrunk, about the principal point
        src = c + (pd - c) / s
        clear = edge_distance(src) > 1.0
        assert np.allclose(out[..., k][clear], (checker(src) * gain)[clear], atol=1e-5)
    flat = m.rgb(np.ones((H + m.pad_lo[1] + m.pad_hi[1], W + m.pad_lo[0] + m.pad_hi[0], 3), np.float32))
    inner = (np.abs(pd - c) < [W / 2 - 2, H / 2 - 2]).all(-1)
    assert np.allclose(flat[..., 1][inner], gain[inner], atol=1e-5)


def test_sensor_noise_exposure_and_gamma():
    rng = np.random.default_rng(0)
    x = np.full((200, 200, 3), 0.25, np.float32)
    lens = LensSpec(exposure=1.0, full_well=1000.0, read_noise=5.0)
    y = noise.sensor(x, lens, rng).astype(np.float64)
    assert abs(y.mean() - 0.5) < 1e-3  # one stop brighter
    expected_var = 0.5 / 1000 + (5.0 / 1000) ** 2  # Poisson electrons + read noise, in rgb units
    assert abs(y.var() / expected_var - 1) < 0.03
    g = noise.sensor(x, LensSpec(gamma=2.2), rng)
    assert np.allclose(g, 0.25 ** (1 / 2.2))
    assert noise.sensor(np.full((4, 4, 3), 3.0, np.float32), LensSpec(), rng).max() == 1.0  # saturation
    glow = np.zeros((41, 41, 3), np.float32)
    glow[20, 20] = 5.0
    b = noise.bloom(glow, 0.5, 1.0, 0.05)
    assert b[20, 25, 0] > 0 and np.isclose(b.sum() - glow.sum(), 0.5 * 4.0 * 3, rtol=0.02)  # excess 4, 3 channels
