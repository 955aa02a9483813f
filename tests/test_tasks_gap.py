"""Gap task: hole outlines, their clearance, gap_mask against an independent rasterisation, free_mask, safe point."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import shapely
from conftest import SPECS
from shapely.geometry import Point, Polygon
from skimage.draw import polygon as raster_polygon

from worldgen.generators import generate_scene
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.spec import HoleSpec, load_spec
from worldgen.tasks import add_task_outputs
from worldgen.tasks.holes import inscribed_circle, outline

SHAPES = ["star", "superellipse", "egg", "infinity", "rectangle", "cartoon", "polygon", "mask"]


def _hole(shape: str, tmp_path) -> str:
    if shape == "polygon":
        return '{shape="polygon", points=[[0.0, 0.0], [0.7, 0.1], [0.5, 0.6], [0.25, 0.3], [0.05, 0.5]], size=0.9}'
    if shape == "mask":
        img = np.zeros((100, 140), np.uint8)
        cv2.ellipse(img, (70, 50), (55, 30), 20, 0, 360, 255, -1)
        cv2.circle(img, (30, 30), 20, 255, -1)
        cv2.imwrite(str(tmp_path / "hole.png"), img)
        return f'{{shape="mask", mask="{tmp_path / "hole.png"}", size=0.9}}'
    return f'{{shape="{shape}", size=0.8}}'


def _spec(tmp_path, shape: str, camera: str = "explore", extra=()):
    return load_spec(
        SPECS / "gap.toml",
        [
            f"generator.gap.holes=[{_hole(shape, tmp_path)}]",
            f'generator.gap.camera="{camera}"',
            "dataset.frames=2",
            "camera.resolution=[160,120]",
            *extra,
        ],
    )


def rasterise(scene, frame: int) -> np.ndarray:
    """The hole polygons projected with K and the world-to-camera pose, filled at pixel centres (skimage)."""
    cam = scene.cameras[0]
    W2C = np.linalg.inv(cam.poses[frame])
    out = np.zeros((cam.height, cam.width), bool)
    for hole in scene.task.holes:
        p = hole.polygon @ W2C[:3, :3].T + W2C[:3, 3]
        uv = (p @ cam.K.T)[:, :2] / p[:, 2:3]
        rr, cc = raster_polygon(uv[:, 1] - 0.5, uv[:, 0] - 0.5, shape=out.shape)  # pixel (i, j) centre = (j+.5, i+.5)
        out[rr, cc] = True
    return out


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.mark.parametrize("shape", SHAPES)
def test_outline_is_simple_scaled_and_its_circle_is_inscribed(shape, tmp_path):
    spec = _spec(tmp_path, shape)
    hole = spec.generator.task().holes[0]
    pts = outline(hole, np.random.default_rng(4))
    poly = Polygon(pts)
    assert poly.is_valid and poly.exterior.is_ccw
    assert np.max(np.ptp(pts, axis=0)) <= (hole.size if isinstance(hole.size, float) else 1.0) + 1e-9
    c, r = inscribed_circle(pts)
    assert poly.contains(Point(c)) and abs(poly.exterior.distance(Point(c)) - r) < 1e-6
    # no inscribed circle is wider: a grid of candidate centres never beats it by more than the tolerance
    xs, ys = np.meshgrid(*(np.linspace(lo, hi, 60) for lo, hi in zip(pts.min(0), pts.max(0))))
    inside = shapely.contains_xy(poly, xs.ravel(), ys.ravel())
    best = max(poly.exterior.distance(Point(x, y)) for x, y in zip(xs.ravel()[inside], ys.ravel()[inside]))
    assert best <= r + 1e-6


@pytest.mark.parametrize("shape,camera", [(s, "explore") for s in SHAPES] + [("star", "approach"), ("egg", "approach")])
def test_gap_mask_matches_rasterised_polygons(shape, camera, tmp_path):
    spec = _spec(tmp_path, shape, camera)
    scene = generate_scene(spec, 0)
    frames = RaycastRenderer().render(scene, 0, {"depth", "instance"})
    add_task_outputs(scene, 0, frames)
    for f, arrays in enumerate(frames):
        ref = rasterise(scene, f)
        assert ref.sum() > 100  # the hole is in view and not tiny
        assert iou(arrays["gap_mask"], ref) >= 0.99
        assert not (arrays["free_mask"] & ~arrays["gap_mask"]).any() and arrays["free_mask"].sum() < ref.sum()


def test_clearance_and_free_mask_follow_robot_radius(tmp_path):
    spec = _spec(tmp_path, "star", extra=["generator.gap.min_clearance=0.08", "generator.gap.robot_radius=0.1"])
    scene = generate_scene(spec, 0)
    assert all(h.radius >= 0.18 for h in scene.task.holes)  # scaled up until the robot clears the rim by 8 cm
    frames = RaycastRenderer().render(scene, 0, {"depth", "instance"})
    add_task_outputs(scene, 0, frames)
    wider = _spec(tmp_path, "star", extra=["generator.gap.min_clearance=0.08", "generator.gap.robot_radius=0.05"])
    s2 = generate_scene(wider, 0)
    f2 = RaycastRenderer().render(s2, 0, {"depth", "instance"})
    add_task_outputs(s2, 0, f2)
    # same layout stream, smaller robot: more of the hole is free (a changed robot_radius is honoured)
    assert f2[0]["free_mask"].sum() > frames[0]["free_mask"].sum()


def test_approach_flies_through_the_safest_point(tmp_path):
    spec = _spec(tmp_path, "egg", "approach", extra=["dataset.frames=4", "generator.gap.approach.speed=2.0"])
    scene = generate_scene(spec, 0)
    eyes = scene.cameras[0].poses[:, :3, 3]
    d = scene.task.goal - eyes[0]
    for e in eyes[1:]:  # every eye on the line from the start through the circle's centre
        off = e - eyes[0]
        assert np.linalg.norm(np.cross(off, d)) / np.linalg.norm(d) < 1e-9
    # the safe point lies inside the gap region (the widest hole dominates the frame)
    frames = RaycastRenderer().render(scene, 0, {"depth", "instance"})
    add_task_outputs(scene, 0, frames)
    u, v = frames[-1]["safe_point"]
    assert frames[-1]["gap_mask"][int(v), int(u)]


def test_textures_modes(tmp_path):
    same = generate_scene(_spec(tmp_path, "star", extra=['generator.gap.textures="same"']), 0)
    diff = generate_scene(_spec(tmp_path, "star", extra=['generator.gap.textures="different"']), 0)
    none = generate_scene(_spec(tmp_path, "star", extra=['generator.gap.textures="none"']), 0)
    tex = lambda s: [o.material.texture for o in s.objects[1:]]  # noqa: E731
    assert tex(same)[0] == tex(same)[1] is not None
    assert None not in tex(diff) and tex(diff)[0] != tex(diff)[1]
    assert tex(none) == [None, None]
    assert cv2.imread(tex(diff)[0]) is not None  # a real image file the Cycles renderer maps


def test_holes_that_do_not_fit_fail_with_the_hole_named(tmp_path):
    from worldgen.generators.gap import GapLayoutError

    spec = _spec(
        tmp_path,
        "star",
        extra=["generator.gap.holes=[{size=0.8, position=[0.0, 0.0]}, {size=0.8, position=[0.1, 0.0]}]"],
    )
    with pytest.raises(GapLayoutError, match=r"generator.gap.holes\[1\]"):
        generate_scene(spec, 0)


def test_hole_spec_rejects_bad_outlines():
    with pytest.raises(ValueError, match="simple polygon"):
        HoleSpec(shape="polygon", points=[(0, 0), (1, 1), (1, 0), (0, 1)])
    with pytest.raises(ValueError, match="needs mask"):
        HoleSpec(shape="mask")
