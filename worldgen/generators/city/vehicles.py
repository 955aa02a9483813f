"""Cars driving along road centrelines: keyframed poses, one per frame, for independently moving objects.

Each car picks a vehicular road (weighted by length), a start along it, a direction (a one-way
road's own) and a speed; it keeps to the right lane (a quarter of the width right of the
centreline, the centre on one-way roads), turns with the road's tangent and stops at the road's
end. Each car draws from its own stream keyed by its index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from ...randomness import draw
from .roads import Street

COLOURS = [
    (0.7, 0.05, 0.05),
    (0.05, 0.1, 0.5),
    (0.85, 0.85, 0.85),
    (0.1, 0.1, 0.1),
    (0.5, 0.5, 0.52),
    (0.9, 0.6, 0.1),
    (0.1, 0.35, 0.15),
]


def car_mesh(rng: np.random.Generator) -> trimesh.Trimesh:
    """A car facing +x, wheels on z = 0, centred on the origin."""
    length, width = rng.uniform(3.8, 4.9), rng.uniform(1.65, 1.9)
    body = trimesh.creation.box(extents=(length, width, 0.75))
    body.apply_translation((0, 0, 0.3 + 0.375))
    cabin = trimesh.creation.box(extents=(length * 0.55, width * 0.9, 0.55))
    cabin.apply_translation((-0.1 * length, 0, 1.05 + 0.275))
    wheels = []
    for sx in (-0.32, 0.32):
        for sy in (-0.5, 0.5):
            w = trimesh.creation.cylinder(radius=0.32, height=0.22, sections=10)
            w.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (1, 0, 0)))
            w.apply_translation((sx * length, sy * (width - 0.1), 0.32))
            wheels.append(w)
    return trimesh.util.concatenate([body, cabin, *wheels])


def car_poses(road: Street, s0: float, sign: int, speed: float, frames: int, fps: float) -> np.ndarray:
    """(frames, 4, 4) poses of a car starting at arc length s0 moving with ``sign`` along the road."""
    poses = np.zeros((frames, 4, 4))
    length = road.line.length
    lane = 0.0 if road.oneway else road.width / 4
    for f in range(frames):
        s = float(np.clip(s0 + sign * speed * f / fps, 0.0, length))
        p, t = road.along(s)
        t = t * sign
        xy = p + np.array([t[1], -t[0]]) * lane
        yaw = math.atan2(t[1], t[0])
        c, s_ = math.cos(yaw), math.sin(yaw)
        poses[f] = [[c, -s_, 0, xy[0]], [s_, c, 0, xy[1]], [0, 0, 1, 0.03], [0, 0, 0, 1]]
    return poses


@dataclass
class Car:
    name: str
    mesh: trimesh.Trimesh  # facing +x, wheels on z = 0
    poses: np.ndarray  # (frames, 4, 4) local-to-world
    colour: tuple[float, float, float]


def vehicles(roads: list[Street], count: int, speed_spec, frames: int, fps: float, rng_for) -> list[Car]:
    """``count`` cars; ``rng_for(k)`` is car k's generator."""
    roads = [r for r in roads if r.kind == "road" and r.cls not in ("track",) and r.line.length > 10.0]
    if not roads or count == 0:
        return []
    lengths = np.array([r.line.length for r in roads])
    out = []
    for k in range(count):
        rng = rng_for(k)
        road = roads[int(rng.choice(len(roads), p=lengths / lengths.sum()))]
        sign = 1 if road.oneway or rng.uniform() < 0.5 else -1
        s0 = rng.uniform(0.0, road.line.length)
        poses = car_poses(road, s0, sign, draw(speed_spec, rng), frames, fps)
        out.append(
            Car(
                name=f"vehicle_{k}_w{road.way_id}",
                mesh=car_mesh(rng),
                poses=poses,
                colour=COLOURS[int(rng.integers(len(COLOURS)))],
            )
        )
    return out
