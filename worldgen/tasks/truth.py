"""Task ground truth carried by a :class:`~worldgen.scene.Scene` (``scene.task``) and written to every frame's NPZ.

Plain dataclasses of numpy arrays, world frame, metres, seconds from frame 0. The NPZ keys are listed
in docs/FORMAT.md "Task scenes"; :func:`metadata` is the only code that names them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Hole:
    polygon: np.ndarray  # (N, 3) world vertices on the wall's front face, counter-clockwise seen from the start
    centre: np.ndarray  # (3,) centre of the largest inscribed circle, world
    radius: float  # its radius: the clearance of a point robot


@dataclass
class GapTruth:
    wall_id: int  # instance id of the foreground wall
    wall_origin: np.ndarray  # (3,) a point of the front face (the wall's centre)
    wall_axes: np.ndarray  # (2, 3) in-plane unit axes (x right, z up): hole coordinates (a, b) -> origin + a·u + b·v
    wall_normal: np.ndarray  # (3,) unit, pointing from the wall towards the start pose
    wall_half_size: tuple[float, float]  # half width, half height of the front face
    holes: list[Hole]
    outlines: list[np.ndarray]  # (N, 2) the holes in wall coordinates (a, b)
    robot_radius: float
    start: np.ndarray  # (3,)
    goal: np.ndarray  # (3,) the safest point: centre of the widest hole's inscribed circle
    kind: str = "gap"


@dataclass
class Obstacle:
    """A forest obstacle: an upright cylinder (``radius``, ``height``), a yawed box (``extents``) or a tree mesh."""

    kind: str  # "cylinder", "box" or "tree"
    instance_id: int
    position: np.ndarray  # (3,) base centre on the ground, world
    radius: float  # footprint radius (cylinder radius; box/tree: bounding radius in the ground plane)
    height: float
    extents: np.ndarray  # (3,) box extents; cylinder: (2r, 2r, h); tree: its axis-aligned bounding box
    yaw: float = 0.0  # radians about z (boxes)


@dataclass
class ForestTruth:
    obstacles: list[Obstacle]
    ground_id: int
    start: np.ndarray
    goal: np.ndarray
    robot_radius: float
    corridor: np.ndarray | None  # (K, 3) polyline kept free of obstacles (solvable layouts), else None
    free_distance: float
    neighbourhood: float
    kind: str = "forest"


@dataclass
class Throw:
    """p(t) = launch_position + launch_velocity·(t − launch_time) + ½·gravity·(t − launch_time)² for t >=
    launch_time."""

    instance_id: int
    name: str
    launch_time: float
    launch_position: np.ndarray
    launch_velocity: np.ndarray
    gravity: np.ndarray  # (3,) zero for a linear (flown) trajectory
    closest_time: float  # of closest approach to the hover position, seconds from frame 0
    closest_point: np.ndarray  # the object's centre then
    closest_distance: float  # to the hover position
    hit: bool  # closest_distance <= body_radius

    def position(self, t: np.ndarray | float) -> np.ndarray:
        """Centre at time(s) ``t`` (held at the launch point before launch)."""
        s = np.maximum(np.asarray(t, dtype=np.float64) - self.launch_time, 0.0)[..., None]
        return self.launch_position + self.launch_velocity * s + 0.5 * self.gravity * s**2


@dataclass
class DodgeTruth:
    throws: list[Throw]
    hover_position: np.ndarray
    body_radius: float
    kind: str = "dodge"


def metadata(task) -> dict[str, np.ndarray]:
    """The task's NPZ keys of one frame (scene-wide values repeated in every frame, so a frame reads alone)."""
    if task is None:
        return {}
    out: dict[str, np.ndarray] = {"task": np.str_(task.kind)}
    if task.kind == "gap":
        polys = [h.polygon for h in task.holes]
        out.update(
            {
                "gap_polygons": np.concatenate(polys).astype(np.float64),
                "gap_polygon_offsets": np.cumsum([0] + [len(p) for p in polys]).astype(np.int64),
                "gap_circle_centres": np.array([h.centre for h in task.holes], dtype=np.float64),
                "gap_circle_radii": np.array([h.radius for h in task.holes], dtype=np.float64),
                "gap_clearance": np.array([h.radius - task.robot_radius for h in task.holes], dtype=np.float64),
                "gap_wall_plane": np.append(task.wall_normal, -float(task.wall_normal @ task.wall_origin)),
                "robot_radius": np.float64(task.robot_radius),
                "start": np.asarray(task.start, np.float64),
                "goal": np.asarray(task.goal, np.float64),
            }
        )
    elif task.kind == "forest":
        obs = task.obstacles
        out.update(
            {
                "obstacle_kinds": np.array([o.kind for o in obs], dtype=np.str_).reshape(-1),
                "obstacle_ids": np.array([o.instance_id for o in obs], dtype=np.uint32).reshape(-1),
                "obstacle_positions": np.array([o.position for o in obs], dtype=np.float64).reshape(-1, 3),
                "obstacle_radii": np.array([o.radius for o in obs], dtype=np.float64).reshape(-1),
                "obstacle_heights": np.array([o.height for o in obs], dtype=np.float64).reshape(-1),
                "obstacle_extents": np.array([o.extents for o in obs], dtype=np.float64).reshape(-1, 3),
                "obstacle_yaws": np.array([o.yaw for o in obs], dtype=np.float64).reshape(-1),
                "corridor": np.zeros((0, 3)) if task.corridor is None else np.asarray(task.corridor, np.float64),
                "robot_radius": np.float64(task.robot_radius),
                "start": np.asarray(task.start, np.float64),
                "goal": np.asarray(task.goal, np.float64),
            }
        )
    else:
        th = task.throws
        out.update(
            {
                "throw_ids": np.array([t.instance_id for t in th], dtype=np.uint32),
                "throw_launch_times": np.array([t.launch_time for t in th], dtype=np.float64),
                "throw_launch_positions": np.array([t.launch_position for t in th], dtype=np.float64),
                "throw_launch_velocities": np.array([t.launch_velocity for t in th], dtype=np.float64),
                "throw_gravity": np.array([t.gravity for t in th], dtype=np.float64),
                "throw_closest_times": np.array([t.closest_time for t in th], dtype=np.float64),
                "throw_closest_points": np.array([t.closest_point for t in th], dtype=np.float64),
                "throw_closest_distances": np.array([t.closest_distance for t in th], dtype=np.float64),
                "throw_hit": np.array([t.hit for t in th], dtype=bool),
                "body_radius": np.float64(task.body_radius),
                "hover_position": np.asarray(task.hover_position, np.float64),
            }
        )
    return out
