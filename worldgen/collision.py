"""Distance from a robot to the nearest obstacle surface: the collision query of the closed loop.

``CollisionWorld.from_scene(scene, frame).distance(p, robot_radius)`` is the signed distance from
the sphere of ``robot_radius`` at ``p`` to the nearest surface of the scene at that frame: > 0 free,
<= 0 touching or penetrating. Exact, not sampled:

- forest cylinders and boxes use their analytic signed distance (the rendered cylinder is a
  64-sided prism, within r·(1 − cos(π/64)) ≈ 0.12 % of r of the analytic one);
- every other object (walls with holes, trees, ground, thrown objects at their frame pose) uses its
  triangles: the exact closest point (trimesh's point-triangle routine, against every triangle of a
  small mesh or the R-tree's candidates of a large one) and, for the sign, whether the point is inside
  the closed component (one watertight part at a time). A component's bounding sphere skips the
  points it cannot be nearest to, which leaves the answer unchanged; the spheres are visited nearest
  first and all measured at once (a city street has thousands of components).

``python bench/bench_collision.py`` times single queries (what the closed loop asks every tick) and batches
against evaluating every shape: on the city street's 1,179 components 1.65 ms a query against 122 ms (visiting
the spheres one by one in Python, as before, took 37 ms).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import trimesh

from .scene import Scene

SMALL_MESH = 4096  # triangles; larger meshes are queried through trimesh's R-tree
PAIRS = 1 << 20  # point-triangle pairs per vectorised batch
BOUNDS = 1 << 22  # point-sphere pairs per batch of nearest()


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

    @cached_property
    def sphere(self) -> tuple[np.ndarray, float]:
        """(centre, radius) of a sphere holding the mesh: the distance to it is a bound below the signed one."""
        centre = (self.mesh.bounds[0] + self.mesh.bounds[1]) / 2
        return centre, float(np.max(np.linalg.norm(self.mesh.vertices - centre, axis=1)))

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        faces = len(self.mesh.faces)
        if faces <= SMALL_MESH:  # every point against every triangle, vectorised: faster than the R-tree here
            tri = self.mesh.triangles
            step = max(1, PAIRS // faces)
            dist = np.concatenate(
                [
                    np.linalg.norm(
                        trimesh.triangles.closest_point(np.tile(tri, (len(q), 1, 1)), np.repeat(q, faces, 0))
                        - np.repeat(q, faces, 0),
                        axis=1,
                    )
                    .reshape(len(q), faces)
                    .min(axis=1)
                    for q in (p[i : i + step] for i in range(0, len(p), step))
                ]
            )
        else:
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
        self._meshes = np.array([k for k, s in enumerate(shapes) if isinstance(s, MeshShape)], dtype=np.int64)
        spheres = [shapes[k].sphere for k in self._meshes]
        self._centres = np.array([c for c, _ in spheres], np.float64).reshape(-1, 3)
        self._radii = np.array([r for _, r in spheres], np.float64)

    @classmethod
    def from_scene(cls, scene: Scene, frame: int = 0, exclude: tuple[int, ...] = ()) -> CollisionWorld:
        """Every object visible at ``frame`` (except instance ids in ``exclude``), posed at that frame."""
        analytic = {}
        task = getattr(scene, "task", None)
        for o in getattr(task, "obstacles", []):
            if o.kind == "cylinder":
                analytic[o.instance_id] = CylinderShape(
                    o.instance_id, np.asarray(o.position, np.float64), o.radius, o.height
                )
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
        # analytic shapes first, then meshes from the cheapest: the order ties go by, and the order meshes whose
        # spheres hold the point (an equal bound, -inf) are tried in, so cheap exact answers prune the costly ones
        return cls(sorted(shapes, key=lambda s: len(s.mesh.faces) if isinstance(s, MeshShape) else -1))

    def nearest(self, position, robot_radius: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(distance, instance id of the nearest obstacle) for (N, 3) or (3,) positions.

        Exact: the analytic shapes are evaluated everywhere; then the meshes, nearest bounding sphere first
        (every sphere's distance to every point in one array operation), each only at the points where its
        sphere could tie or beat the nearest surface found so far, until no sphere can; ties go to the earlier
        shape.
        """
        p = np.atleast_2d(np.asarray(position, dtype=np.float64))
        best = np.full(len(p), np.inf)
        ids = np.zeros(len(p), dtype=np.uint32)
        by = np.full(len(p), len(self.shapes))  # the index of the shape that gave ``best``

        def offer(k: int, todo: np.ndarray, d: np.ndarray) -> None:
            better = (d < best[todo]) | ((d == best[todo]) & (k < by[todo]))
            best[todo[better]], ids[todo[better]], by[todo[better]] = d[better], self.shapes[k].instance_id, k

        everywhere = np.arange(len(p))
        for k, s in enumerate(self.shapes):
            if not isinstance(s, MeshShape):
                offer(k, everywhere, s.signed_distance(p))
        step = max(1, BOUNDS // max(1, len(self._meshes)))
        for lo in range(0, len(p) if len(self._meshes) else 0, step):
            chunk = np.arange(lo, min(lo + step, len(p)))
            gap = np.linalg.norm(p[chunk][None] - self._centres[:, None], axis=2) - self._radii[:, None]
            bound = np.where(gap > 0, gap, -np.inf)  # (meshes, points): below each mesh's signed distance
            first = bound.min(axis=1)
            for m in np.argsort(first, kind="stable"):
                if first[m] > best[chunk].max():
                    break  # this sphere and every later one are farther than the nearest surface at every point
                todo = chunk[bound[m] <= best[chunk]]
                if len(todo):
                    k = int(self._meshes[m])
                    offer(k, todo, self.shapes[k].signed_distance(p[todo]))
        return best - robot_radius, ids

    def distance(self, position, robot_radius: float = 0.0):
        """Signed distance from the robot sphere's surface to the nearest obstacle surface (metres)."""
        d, _ = self.nearest(position, robot_radius)
        return float(d[0]) if np.ndim(position) == 1 else d
