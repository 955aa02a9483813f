"""Forest task (thesis ch. 2.3.4 / 5.3.2.3): cylinders, boxes or procedural trees between a start and a goal.

The field spans x in [0, area_x] (start to goal) and y in [-area_y/2, area_y/2]; the start is 1 m before
it and the goal 1 m after it, on y = 0 at ``flight_height``. Obstacles are drawn uniformly at ``density``
per m², ``min_spacing`` apart (footprint circles). ``solvable`` first draws a corridor, a polyline from
start to goal through random waypoints, and rejects every obstacle whose footprint comes within
``robot_radius`` + 5 cm of it, so a collision-free path always exists. Trees stand on uneven ground (a sum
of random sines, evaluated exactly at each tree's base). Instance ids: 1 ground, 2.. obstacles.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation
from shapely.geometry import LineString, Point

from ..randomness import draw, scene_rng
from ..scene import Material, Scene, SceneObject
from ..spec import Spec
from ..tasks.truth import ForestTruth, Obstacle
from ..transforms import look_at, pose_matrix
from .common import STREAM_LAYOUT, make_camera, make_sun

CLASSES = ["background", "ground", "cylinder", "box", "tree"]
CORRIDOR_MARGIN = 0.05  # metres beyond robot_radius kept free around the corridor
STREAM_PRESET = 20
CYLINDER_SECTIONS = 64


def class_names(spec: Spec) -> list[str]:
    return list(CLASSES)


@dataclasses.dataclass(frozen=True)
class Ground:
    """z(x, y) = relief · Σ a_k sin(k_k · (x, y) + φ_k) / Σ a_k: smooth, exact anywhere."""

    relief: float
    k: np.ndarray  # (n, 2) wave vectors, rad/m
    a: np.ndarray
    phase: np.ndarray

    def height(self, x, y):
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        s = np.sin(np.multiply.outer(x, self.k[:, 0]) + np.multiply.outer(y, self.k[:, 1]) + self.phase)
        return self.relief * (s @ self.a) / self.a.sum()


def _ground(relief: float, rng: np.random.Generator) -> Ground:
    n = 6
    ang = rng.uniform(0, 2 * math.pi, n)
    wl = rng.uniform(1.5, 6.0, n)  # wavelengths, metres
    k = np.stack([np.cos(ang), np.sin(ang)], axis=1) * (2 * math.pi / wl)[:, None]
    return Ground(relief, k, rng.uniform(0.5, 1.0, n), rng.uniform(0, 2 * math.pi, n))


def _ground_mesh(g: Ground, x0, x1, y0, y1, step: float = 0.25) -> trimesh.Trimesh:
    xs, ys = np.arange(x0, x1 + step / 2, step), np.arange(y0, y1 + step / 2, step)
    X, Y = np.meshgrid(xs, ys)
    top = np.stack([X.ravel(), Y.ravel(), g.height(X.ravel(), Y.ravel())], axis=1)
    nx, ny = len(xs), len(ys)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return trimesh.Trimesh(top, faces, process=False)


def _tree(rng: np.random.Generator, H: float, tr: float, cr: float) -> trimesh.Trimesh:
    """A procedural tree, base at the origin, within ``max(cr, tr)`` of its axis: a trunk, a few branches and a
    conifer or broadleaf crown (each part a closed mesh of its own)."""
    parts = []
    trunk_h = H * rng.uniform(0.45, 0.7)
    trunk = trimesh.creation.cone(radius=tr, height=trunk_h * 1.6, sections=12)
    trunk = trunk.slice_plane([0, 0, trunk_h], [0, 0, -1], cap=True)
    parts.append(trunk)
    for _ in range(int(rng.integers(2, 5))):  # branches leaning out of the trunk
        L, z = rng.uniform(0.4, 0.9) * cr, rng.uniform(0.5, 0.95) * trunk_h
        b = trimesh.creation.cylinder(radius=tr * 0.3, height=L, sections=8)
        b.apply_translation([0, 0, L / 2])
        b.apply_transform(
            pose_matrix((0, 0, z), Rotation.from_euler("zy", [rng.uniform(0, 360), rng.uniform(45, 80)], degrees=True))
        )
        parts.append(b)
    if rng.uniform() < 0.5:  # conifer: stacked cones
        levels = int(rng.integers(2, 5))
        for i in range(levels):
            r = cr * (1 - i / (levels + 1))
            c = trimesh.creation.cone(radius=r, height=(H - trunk_h * 0.6) / levels * 1.6, sections=16)
            c.apply_translation([0, 0, trunk_h * 0.6 + i * (H - trunk_h * 0.6) / levels])
            parts.append(c)
    else:  # broadleaf: overlapping ellipsoid blobs
        for _ in range(int(rng.integers(3, 7))):
            s = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
            rad = cr * rng.uniform(0.45, 0.75)
            s.apply_scale([rad, rad * rng.uniform(0.8, 1.0), rad * rng.uniform(0.6, 0.9)])
            off = rng.uniform(-1, 1, 2) * (cr - rad)
            s.apply_translation([off[0], off[1], H - rad * 0.9])
            parts.append(s)
    return trimesh.util.concatenate(parts)


def _corridor(f, rng: np.random.Generator, start, goal) -> np.ndarray:
    ax, ay = f.area
    k = int(draw(f.corridor_waypoints, rng))
    half = max(ay / 2 - f.robot_radius - 0.3, 0.0)
    xs = np.linspace(0, ax, k + 2)[1:-1]
    mid = np.stack([xs, rng.uniform(-half, half, k), np.full(k, start[2])], axis=1)
    return np.concatenate([start[None], mid, goal[None]])


def generate(spec: Spec, index: int) -> Scene:
    f, ds = spec.generator.task(), spec.dataset
    rng = scene_rng(ds.seed, index, STREAM_LAYOUT)
    ax, ay = f.area
    height = float(draw(f.flight_height, rng))
    start, goal = np.array([-1.0, 0.0, height]), np.array([ax + 1.0, 0.0, height])
    ground = _ground(float(draw(f.ground_relief, rng)) if f.obstacles == "trees" else 0.0, rng)
    corridor = _corridor(f, rng, start, goal) if f.solvable else None
    path = LineString(corridor[:, :2]) if corridor is not None else None
    count = int(round(float(draw(f.density, rng)) * ax * ay))
    spacing = float(draw(f.min_spacing, rng))
    cls = {n: i for i, n in enumerate(CLASSES)}
    frames = ds.frames
    margin = 6.0
    step = 0.25 if ground.relief > 0 else ax + ay + 2 * margin  # flat: one quad
    objects = [
        SceneObject(
            "ground",
            _ground_mesh(ground, -margin, ax + margin, -ay / 2 - margin, ay / 2 + margin, step),
            np.repeat(np.eye(4)[None], frames, 0),
            1,
            cls["ground"],
            Material("ground", tuple(draw(list(f.ground_color), rng)), 0.95),
        )
    ]
    obstacles: list[Obstacle] = []
    for _ in range(50 * count):
        if len(obstacles) >= count:
            break
        x, y = rng.uniform(0, ax), rng.uniform(-ay / 2, ay / 2)
        yaw = 0.0
        if f.obstacles == "cylinders":
            r, h = float(draw(f.cylinder_diameter, rng)) / 2, float(draw(f.cylinder_height, rng))
            mesh = trimesh.creation.cylinder(radius=r, height=h, sections=CYLINDER_SECTIONS)
            mesh.apply_translation([0, 0, h / 2])
            extents, foot = np.array([2 * r, 2 * r, h]), r
        elif f.obstacles == "boxes":
            e = np.array(draw(list(f.box_size[int(rng.integers(len(f.box_size)))]), rng), dtype=np.float64)
            yaw = float(rng.uniform(0, math.pi))
            mesh = trimesh.creation.box(extents=e)
            mesh.apply_translation([0, 0, e[2] / 2])
            extents, foot, h = e, float(np.hypot(e[0], e[1]) / 2), float(e[2])
        else:  # the mesh is built only once the footprint is accepted
            H, tr = float(draw(f.tree_height, rng)), float(draw(f.trunk_radius, rng))
            cr = float(draw(f.crown_radius, rng))
            mesh, foot, h = None, max(cr, tr), H
        if path is not None and path.distance(Point(x, y)) < foot + f.robot_radius + CORRIDOR_MARGIN:
            continue
        if any(math.hypot(x - o.position[0], y - o.position[1]) < foot + o.radius + spacing for o in obstacles):
            continue
        if mesh is None:
            mesh = _tree(rng, H, tr, cr)
            extents = mesh.extents.copy()
            foot, h = float(np.max(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]))), float(mesh.bounds[1, 2])
        base = np.array([x, y, float(ground.height(x, y))])
        iid = len(objects) + 1
        kind = {"cylinders": "cylinder", "boxes": "box", "trees": "tree"}[f.obstacles]
        obstacles.append(Obstacle(kind, iid, base, foot, h, extents, yaw))
        pose = pose_matrix(base, Rotation.from_euler("z", yaw))
        tone = rng.uniform(0.6, 1.0)
        color = {
            "cylinder": (0.15 * tone, 0.35 * tone, 0.8 * tone),
            "box": (0.7 * tone, 0.5 * tone, 0.3 * tone),
            "tree": (0.25 * tone, 0.45 * tone, 0.2 * tone),
        }[kind]
        objects.append(
            SceneObject(
                f"{kind}_{len(obstacles) - 1}",
                mesh,
                np.repeat(pose[None], frames, 0),
                iid,
                cls[kind],
                Material(kind, color, 0.8),
                smooth=kind == "cylinder",
            )
        )
    camera = make_camera(spec, index)
    if f.camera == "corridor":
        crng = scene_rng(ds.seed, index, STREAM_PRESET)
        camera = dataclasses.replace(camera, poses=_fly(corridor, float(draw(f.speed, crng)), frames, ds.fps))
    truth = ForestTruth(
        obstacles=obstacles,
        ground_id=1,
        start=start,
        goal=goal,
        robot_radius=f.robot_radius,
        corridor=corridor,
        free_distance=f.free_distance,
        neighbourhood=f.neighbourhood,
    )
    return Scene(
        index=index,
        seed=ds.seed,
        fps=ds.fps,
        frames=frames,
        objects=objects,
        cameras=[camera],
        lights=[make_sun(spec, index)],
        class_names=class_names(spec),
        background_color=tuple(spec.render.background),
        task=truth,
    )


def _fly(corridor: np.ndarray, speed: float, frames: int, fps: float) -> np.ndarray:
    """Poses along the corridor polyline at ``speed``, looking 1 m ahead along it (held at the goal)."""
    seg = np.linalg.norm(np.diff(corridor, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])

    def at(d):
        d = np.clip(d, 0.0, s[-1])
        return np.stack([np.interp(d, s, corridor[:, k]) for k in range(3)], axis=-1)

    dist = speed * np.arange(frames) / fps
    eyes, ahead = at(dist), at(dist + 1.0)
    end_dir = corridor[-1] - corridor[-2]
    ahead = np.where(
        np.linalg.norm(ahead - eyes, axis=1)[:, None] < 1e-6, eyes + end_dir / np.linalg.norm(end_dir), ahead
    )
    return np.stack([look_at(e, a) for e, a in zip(eyes, ahead)])
