"""Gap task (GapFlyt, thesis ch. 2.3.5 / 5.3.2.2): a near-planar wall with holes of unknown shape before a far wall.

World layout: the start pose is at (x, 0, camera_height) looking along +y; the foreground wall's front
face is the plane y = foreground_distance, centred at (0, foreground_distance, camera_height), a slab of
``wall_thickness`` with the holes cut through; the background wall stands at y = background_distance;
a floor lies at z = 0. Hole coordinates (a, b) on the wall are world (a, foreground_distance,
camera_height + b). Instance ids: 1 floor, 2 foreground wall, 3 background wall. Randomness: layout
(holes, textures) and camera come from separate streams.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import trimesh
from shapely.geometry import Polygon, box

from ..randomness import draw, scene_rng
from ..scene import Material, Scene, SceneObject
from ..spec import Spec
from ..tasks.holes import inscribed_circle, outline
from ..tasks.truth import GapTruth, Hole
from ..textures import photo_texture, planar_uv
from ..transforms import look_at
from .common import STREAM_LAYOUT, make_camera, make_sun

FLOOR, WALL, BACK = 1, 2, 3
STREAM_PRESET = 20  # the camera preset's draws (make_camera keeps STREAM_CAMERA)
CLASSES = ["background", "ground", "foreground_wall", "background_wall"]


class GapLayoutError(ValueError):
    """The holes do not fit on the wall."""


def class_names(spec: Spec) -> list[str]:
    return list(CLASSES)


def _place(
    outlines: list[np.ndarray], fixed: list, half: tuple[float, float], rng: np.random.Generator
) -> list[np.ndarray]:
    """Outlines moved to their positions: given ones as they are, the others at random in the middle half of
    the wall, 10 cm apart from every other hole and 10 cm inside the wall."""
    hw, hh = half
    placed: list[Polygon] = []
    out = []
    inner = box(-hw + 0.1, -hh + 0.1, hw - 0.1, hh - 0.1)
    for k, (pts, pos) in enumerate(zip(outlines, fixed)):
        for _ in range(500):
            centre = (
                np.asarray(pos, np.float64) if pos is not None else rng.uniform([-hw / 2, -hh / 2], [hw / 2, hh / 2])
            )
            moved = pts + centre
            poly = Polygon(moved)
            if inner.contains(poly) and all(poly.distance(q) >= 0.1 for q in placed):
                break
            if pos is not None:
                raise GapLayoutError(
                    f"generator.gap.holes[{k}]: at {list(pos)} it overlaps another hole or leaves the wall"
                )
        else:
            raise GapLayoutError(f"generator.gap.holes[{k}]: no room on the {2 * hw:g} x {2 * hh:g} m wall")
        placed.append(poly)
        out.append(moved)
    return out


def _wall_pose(fg: float, thickness: float, height: float) -> np.ndarray:
    """Local (a, b, c) of the extruded wall -> world (a, fg + thickness - c, height + b): c = thickness is the face."""
    P = np.eye(4)
    P[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    P[:3, 3] = (0.0, fg + thickness, height)
    return P


def _materials(g, rng: np.random.Generator) -> tuple[Material, Material]:
    if g.textures == "none":
        hues = rng.uniform(0.3, 0.8, size=(2, 3))
        return Material("foreground_wall", tuple(hues[0]), 0.8), Material("background_wall", tuple(hues[1]), 0.8)
    choices = list(g.texture_choices)
    if g.textures == "same":
        names = [choices[int(rng.integers(len(choices)))]] * 2
    else:
        idx = rng.permutation(len(choices))
        names = [choices[idx[0]], choices[idx[min(1, len(choices) - 1)]]]
    mats = []
    for who, name in zip(("foreground_wall", "background_wall"), names):
        path, mean = photo_texture(name)
        mats.append(Material(who, mean, 0.8, texture=path))
    return mats[0], mats[1]


def generate(spec: Spec, index: int) -> Scene:
    g, ds = spec.generator.task(), spec.dataset
    rng = scene_rng(ds.seed, index, STREAM_LAYOUT)
    fg, bg = float(draw(g.foreground_distance, rng)), float(draw(g.background_distance, rng))
    if bg <= fg + g.wall_thickness:
        raise GapLayoutError(
            f"generator.gap: background_distance {bg:.3f} is not behind the foreground wall "
            f"({fg:.3f} + {g.wall_thickness})"
        )
    w, h = (float(v) for v in draw(list(g.wall_size), rng))
    height = float(draw(g.camera_height, rng))
    shapes = []
    for hole in g.holes:
        pts = outline(hole, rng)
        _, r = inscribed_circle(pts)
        need = g.robot_radius + g.min_clearance if g.min_clearance is not None else 0.0
        if r < need:  # scale up about the outline's own centre until the robot clears the rim
            pts = pts * (need / r) * (1 + 1e-6)
        shapes.append(pts)
    fixed = [
        None if hole.position is None else tuple(float(v) for v in draw(list(hole.position), rng)) for hole in g.holes
    ]
    outlines = _place(shapes, fixed, (w / 2, h / 2), rng)
    face = Polygon(box(-w / 2, -h / 2, w / 2, h / 2).exterior.coords, [o[::-1] for o in outlines])
    wall_mesh = planar_uv(
        trimesh.creation.extrude_polygon(face, g.wall_thickness), (0, 1), float(draw(g.texture_tile, rng))
    )
    fg_mat, bg_mat = _materials(g, rng)

    frames = ds.frames
    wall_pose = _wall_pose(fg, g.wall_thickness, height)
    back_w, back_h = 4.0 * w + 2.0 * bg, 2.0 * h + bg
    back_mesh = planar_uv(trimesh.creation.box(extents=(back_w, 0.1, back_h)), (0, 2), float(draw(g.texture_tile, rng)))
    back_pose = np.eye(4)
    back_pose[:3, 3] = (0.0, bg + 0.05, back_h / 2 - 0.5)
    floor_mesh = trimesh.creation.box(extents=(back_w, bg + 4.0, 0.2))
    floor_pose = np.eye(4)
    floor_pose[:3, 3] = (0.0, (bg + 4.0) / 2 - 3.0, -0.1)
    still = lambda P: np.repeat(P[None], frames, axis=0)  # noqa: E731  (a static pose for every frame)
    objects = [
        SceneObject("floor", floor_mesh, still(floor_pose), FLOOR, 1, Material("floor", (0.35, 0.33, 0.3), 0.9)),
        SceneObject("foreground_wall", wall_mesh, still(wall_pose), WALL, 2, fg_mat),
        SceneObject("background_wall", back_mesh, still(back_pose), BACK, 3, bg_mat),
    ]

    origin = np.array([0.0, fg, height])
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    holes = []
    for pts in outlines:
        c, r = inscribed_circle(pts)
        holes.append(Hole(polygon=origin + pts @ axes, centre=origin + c @ axes, radius=r))
    best = max(range(len(holes)), key=lambda i: holes[i].radius)
    camera = make_camera(spec, index)
    crng = scene_rng(ds.seed, index, STREAM_PRESET)
    start, poses = _camera_path(g, camera.poses, frames, ds.fps, height, holes[best].centre, crng)
    truth = GapTruth(
        wall_id=WALL,
        wall_origin=origin,
        wall_axes=axes,
        wall_normal=np.array([0.0, -1.0, 0.0]),
        wall_half_size=(w / 2, h / 2),
        holes=holes,
        outlines=outlines,
        robot_radius=g.robot_radius,
        start=start,
        goal=holes[best].centre,
    )
    return Scene(
        index=index,
        seed=ds.seed,
        fps=ds.fps,
        frames=frames,
        objects=objects,
        cameras=[dataclasses.replace(camera, poses=poses)],
        lights=[make_sun(spec, index)],
        class_names=class_names(spec),
        background_color=tuple(spec.render.background),
        task=truth,
    )


def _camera_path(
    g, spec_poses: np.ndarray, frames: int, fps: float, height: float, goal: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """(start position, per-frame poses) of the camera preset."""
    if g.camera == "spec":
        return spec_poses[0, :3, 3].copy(), spec_poses
    view = g.explore if g.camera == "explore" else g.approach
    j = float(draw(view.start_jitter, rng))
    start = np.array([rng.uniform(-j, j), 0.0, height + rng.uniform(-j, j)])
    t = np.arange(frames) / fps
    if g.camera == "explore":
        if view.pattern == "diagonal":
            sx, sz = rng.choice([-1.0, 1.0], size=2)
            d = np.array([sx, 0.0, sz]) / math.sqrt(2)
        else:
            a = rng.uniform(0, 2 * math.pi)
            d = np.array([math.cos(a), 0.0, math.sin(a)])
        s = np.linspace(0.0, 1.0, frames) if frames > 1 else np.zeros(1)
        eyes = start + float(draw(view.amplitude, rng)) * s[:, None] * d
        return start, np.stack([look_at(e, e + [0.0, 1.0, 0.0]) for e in eyes])
    d = (goal - start) / np.linalg.norm(goal - start)
    eyes = start + float(draw(view.speed, rng)) * t[:, None] * d
    return start, np.stack([look_at(e, e + d) for e in eyes])
