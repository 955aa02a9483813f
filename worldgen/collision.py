"""Distance from a robot to the nearest obstacle surface: the collision query of the closed loop.

``CollisionWorld.from_scene(scene, frame).distance(p, robot_radius)`` is the signed distance from
the sphere of ``robot_radius`` at ``p`` to the nearest surface of the scene at that frame: > 0 free,
<= 0 touching or penetrating. Exact, not sampled:

- forest cylinders and boxes use their analytic signed distance (the rendered cylinder is a
  64-sided prism, within r·(1 − cos(π/64)) ≈ 0.12 % of r of the analytic one);
- every other object (walls with holes, trees, ground, thrown objects at their frame pose) uses its
  triangles: the exact closest point (trimesh, an R-tree over the triangles) and, for the sign,
  whether the point is inside the closed component (one watertight part at a time).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .scene import Scene


@dataclass(frozen=True)
class CylinderShape:
    """Upright capped cylinder: base centre ``base``, ``radius``, ``height`` along +z."""

    instance_id: int
    base: np.ndarray
    radius: float
    height: float

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        dr = np.hypot(p[:, 0] - self.base[0], p[:, 1] - self.base[1]) - self.radius
        dz = np.abs(p[:, 2] - (self.base[2] + self.height / 2)) - self.height / 2
        q = np.stack([dr, dz], axis=1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@dataclass(frozen=True)
class BoxShape:
    """Oriented box: ``pose`` (4x4 centre-to-world) and full ``extents``."""

    instance_id: int
    pose: np.ndarray
    extents: np.ndarray

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        local = (p - self.pose[:3, 3]) @ self.pose[:3, :3]
        q = np.abs(local) - np.asarray(self.extents) / 2
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@dataclass(frozen=True)
class MeshShape:
    """One connected component of an object's mesh, in world coordinates."""

    instance_id: int
    mesh: trimesh.Trimesh

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        _, dist, _ = trimesh.proximity.closest_point(self.mesh, p)
        if self.mesh.is_watertight:
            dist = np.where(self.mesh.contains(p), -dist, dist)
        return dist


class CollisionWorld:
    """The obstacle surfaces of one frame of a scene."""

    def __init__(self, shapes: list):
        if not shapes:
            raise ValueError("collision world: no obstacles")
        self.shapes = shapes

    @classmethod
    def from_scene(cls, scene: Scene, frame: int = 0, exclude: tuple[int, ...] = ()) -> "CollisionWorld":
        """Every object visible at ``frame`` (except instance ids in ``exclude``), posed at that frame."""
        analytic = {}
        task = getattr(scene, "task", None)
        for o in getattr(task, "obstacles", []):
            if o.kind == "cylinder":
                analytic[o.instance_id] = CylinderShape(o.instance_id, np.asarray(o.position, np.float64),
                                                        o.radius, o.height)
            elif o.kind == "box":
                c, s = np.cos(o.yaw), np.sin(o.yaw)
                pose = np.eye(4)
                pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
                pose[:3, 3] = np.asarray(o.position) + [0.0, 0.0, o.extents[2] / 2]
                analytic[o.instance_id] = BoxShape(o.instance_id, pose, np.asarray(o.extents, np.float64))
        shapes = []
        for obj in scene.objects:
            if obj.instance_id in exclude or not obj.visible_at(frame):
                continue
            if obj.instance_id in analytic:
                shapes.append(analytic[obj.instance_id])
                continue
            world = obj.mesh.copy()
            world.apply_transform(obj.poses[frame])
            parts = world.split(only_watertight=False) if world.body_count > 1 else [world]
            shapes += [MeshShape(obj.instance_id, part) for part in parts]
        return cls(shapes)

    def nearest(self, position, robot_radius: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(distance, instance id of the nearest obstacle) for (N, 3) or (3,) positions."""
        p = np.atleast_2d(np.asarray(position, dtype=np.float64))
        d = np.stack([s.signed_distance(p) for s in self.shapes])  # (shapes, N)
        k = np.argmin(d, axis=0)
        ids = np.array([self.shapes[i].instance_id for i in k], dtype=np.uint32)
        return d[k, np.arange(len(p))] - robot_radius, ids

    def distance(self, position, robot_radius: float = 0.0):
        """Signed distance from the robot sphere's surface to the nearest obstacle surface (metres)."""
        d, _ = self.nearest(position, robot_radius)
        return float(d[0]) if np.ndim(position) == 1 else d
