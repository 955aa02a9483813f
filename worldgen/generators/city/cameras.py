"""City camera presets (street, drone, orbit, satellite) and the ground region a camera can see.

Presets need the map (roads, extent), so the generator builds them rather than
worldgen.trajectory: ``street`` drives along a random vehicular road in its right lane at eye
height looking ahead; ``drone`` flies a straight line at an altitude over a random point of the
crop, heading into it (within 90 degrees of the centre's direction), pitched down, with per-frame
Gaussian jitter; ``orbit`` circles the map centre;
``satellite`` looks straight down through an orthographic camera (north up, x east) at a ground
resolution in m/px. ``spec`` uses the generic ``[camera]`` motion. Intrinsics of the perspective
presets come from ``[camera]`` (fov or fx/fy/cx/cy).

:func:`visible_region` is the xy shadow of the camera's view volume (per frame, truncated at
``view_distance``, between the ground and the tallest possible building), unioned over frames:
geometry wholly outside it cannot appear in any frame, so the generator does not build it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from shapely.geometry import LineString, MultiPoint, Point
from shapely.ops import unary_union

from ...camera_models import unproject
from ...randomness import draw
from ...scene import Camera
from ...spec import Spec
from ...transforms import look_at
from ..common import make_camera
from .roads import Street

SKY_LIMIT = 400.0  # m: nothing the city builds is taller; the view volume is clipped to [-1, SKY_LIMIT]


def _intrinsics(spec: Spec) -> np.ndarray:
    fx, fy, cx, cy = spec.camera.intrinsics()
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def street_poses(
    roads: list[Street], view, frames: int, fps: float, rng: np.random.Generator, centre=(0.0, 0.0)
) -> np.ndarray:
    """Drive along one road; two-way roads are driven in the direction that heads towards ``centre``."""
    if not roads:
        raise ValueError("generator.city.camera.preset = 'street': the crop holds no vehicular road")
    eye_h, speed = draw(view.eye_height, rng), draw(view.speed, rng)
    ahead, pitch = draw(view.look_ahead, rng), math.radians(draw(view.pitch, rng))
    travel = speed * (frames - 1) / fps
    lengths = np.array([r.line.length for r in roads])
    long_enough = np.flatnonzero(lengths >= travel + 1.0)
    pool = long_enough if len(long_enough) else np.array([int(np.argmax(lengths))])
    road = roads[int(pool[rng.integers(len(pool))])]
    s0 = rng.uniform(0.0, max(road.line.length - travel, 0.0))
    start, tangent = road.along(s0)
    sign = 1 if road.oneway or float(np.dot(np.asarray(centre) - start, tangent)) >= 0 else -1
    if sign < 0:
        s0 = road.line.length - s0 - travel if road.line.length > travel else 0.0
    poses = []
    for f in range(frames):
        s = s0 + speed * f / fps
        s = s if sign > 0 else road.line.length - s
        p, t = road.along(s)
        t = t * sign
        lane = 0.0 if road.oneway else road.width / 4
        eye = np.array([*(p + np.array([t[1], -t[0]]) * lane), eye_h])
        target = eye + np.array([t[0] * math.cos(pitch), t[1] * math.cos(pitch), math.sin(pitch)]) * ahead
        poses.append(look_at(eye, target))
    return np.stack(poses)


def drone_poses(region, view, frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    x0, y0, x1, y1 = region.bounds
    for _ in range(100):
        start = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if region.contains(Point(start)):
            break
    inward = np.asarray(region.centroid.coords[0]) - start  # head into the map, within +-90 degrees
    heading = math.atan2(inward[1], inward[0]) + rng.uniform(-math.pi / 2, math.pi / 2)
    alt, speed = draw(view.altitude, rng), draw(view.speed, rng)
    pitch, sigma = math.radians(draw(view.pitch, rng)), draw(view.jitter, rng)
    h = np.array([math.cos(heading), math.sin(heading)])
    look = np.array([h[0] * math.cos(pitch), h[1] * math.cos(pitch), math.sin(pitch)])
    noise = rng.normal(0.0, 1.0, size=(frames, 3))
    poses = []
    for f in range(frames):
        eye = np.array([*(start + h * speed * f / fps), alt]) + sigma * noise[f]
        poses.append(look_at(eye, eye + 10.0 * look))
    return np.stack(poses)


def orbit_poses(view, frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    r, alt = draw(view.radius, rng), draw(view.altitude, rng)
    centre = np.array([*draw(list(view.offset), rng), 0.0])
    a0, rate = math.radians(draw(view.start_angle, rng)), math.radians(draw(view.degrees_per_second, rng))
    poses = []
    for f in range(frames):
        a = a0 + rate * f / fps
        poses.append(look_at(centre + np.array([r * math.cos(a), r * math.sin(a), alt]), centre))
    return np.stack(poses)


def satellite_camera(spec: Spec, view, frames: int, rng: np.random.Generator) -> Camera:
    """Orthographic, looking down: image x = east, image y (down) = south, K[0, 0] = 1 / (m/px)."""
    gsd = draw(view.ground_resolution, rng)
    cx, cy = draw(list(view.offset), rng)
    w, h = spec.camera.resolution
    K = np.array([[1.0 / gsd, 0.0, w / 2], [0.0, 1.0 / gsd, h / 2], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = (1, 0, 0), (0, -1, 0), (0, 0, -1)
    pose[:3, 3] = (cx, cy, view.altitude)
    return Camera(
        name="cam0", width=w, height=h, K=K, poses=np.repeat(pose[None], frames, axis=0), model="orthographic"
    )


def city_camera(spec: Spec, index: int, roads: list[Street], crop, rng: np.random.Generator) -> Camera:
    """The camera of scene ``index`` from the city's preset (``rng``: the scene's camera stream)."""
    view = spec.generator.city.camera
    frames, fps = spec.dataset.frames, spec.dataset.fps
    w, h = spec.camera.resolution
    if view.preset == "spec":
        return make_camera(spec, index)
    if view.preset == "satellite":
        return satellite_camera(spec, view.satellite, frames, rng)
    if view.preset == "street":
        poses = street_poses(
            _inside([r for r in roads if r.kind == "road"], crop),
            view.street,
            frames,
            fps,
            rng,
            np.asarray(crop.centroid.coords[0]),
        )
    elif view.preset == "drone":
        poses = drone_poses(crop, view.drone, frames, fps, rng)
    else:
        poses = orbit_poses(view.orbit, frames, fps, rng)
    return Camera(name="cam0", width=w, height=h, K=_intrinsics(spec), poses=poses)


def _inside(roads: list[Street], crop) -> list[Street]:
    """The roads cut to their longest stretch inside the crop (the drive stays on the map)."""
    out = []
    for r in roads:
        pieces = [
            g
            for g in getattr(r.line.intersection(crop), "geoms", [r.line.intersection(crop)])
            if isinstance(g, LineString) and g.length > 1.0
        ]
        if pieces:
            out.append(replace(r, line=max(pieces, key=lambda g: g.length)))
    return out


def _clip_segment(p: np.ndarray, q: np.ndarray, lo: float, hi: float) -> list[np.ndarray]:
    """The end points of segment pq clipped to the slab lo <= z <= hi (empty if it misses)."""
    t0, t1 = 0.0, 1.0
    dz = q[2] - p[2]
    for bound, sign in ((lo, 1.0), (hi, -1.0)):
        if abs(dz) < 1e-12:
            if sign * (p[2] - bound) < 0:
                return []
            continue
        t = (bound - p[2]) / dz
        if sign * dz > 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
    if t0 > t1:
        return []
    return [p + t0 * (q - p), p + t1 * (q - p)]


def visible_region(camera: Camera, view_distance: float):
    """Shapely polygon (x, y) covering every point the camera can see in any frame (see module doc)."""
    if camera.model not in ("pinhole", "orthographic"):  # wide-angle: everything within view_distance
        return unary_union([Point(p[:2, 3]).buffer(view_distance) for p in camera.poses])
    corners = np.array([[0, 0], [camera.width, 0], [camera.width, camera.height], [0, camera.height]], float)
    depth = view_distance if camera.model == "pinhole" else SKY_LIMIT + 2 * float(np.max(camera.poses[:, 2, 3]))
    shadows = []
    for f, pose in enumerate(camera.poses):
        o, d, _ = unproject(camera.model, camera.intrinsics(f), corners)
        near = o @ pose[:3, :3].T + pose[:3, 3]
        far = (o + d * depth) @ pose[:3, :3].T + pose[:3, 3]
        edges = [(near[i], near[(i + 1) % 4]) for i in range(4)] + [(far[i], far[(i + 1) % 4]) for i in range(4)]
        edges += [(near[i], far[i]) for i in range(4)]
        pts = [x[:2] for p, q in edges for x in _clip_segment(p, q, -1.0, SKY_LIMIT)]
        if pts:
            shadows.append(MultiPoint(pts).convex_hull.buffer(1.0))
    return unary_union(shadows) if shadows else Point(camera.poses[0][:2, 3]).buffer(1.0)
