"""A task scene as the closed loop sees it: render the camera at the vehicle's pose, ask the distance.

Frames. The simulated vehicle flies in local NED (mavdeploy.sim), north along the scene's +x: ``world = start + (n,
-e, -d)``, yaw clockwise from north in
NED is ``-yaw`` about the scene's +z. The NED origin is the ground below the start (the simulator's
ground is its z = 0), so the vehicle starts at ``d = -start_z``. The camera is the scene's first camera's intrinsics
mounted
level on the vehicle, looking along its heading (OpenCV frame: x right, y down, z forward).

Street (the car). A city scene (its class table has roads) seen by the ``street`` camera preset is the
car's task: the rover starts where the street camera's first frame is, facing along the road, and its
goal is where the last frame is (``speed * (frames - 1) / fps`` metres along the same road, bends
included; the camera's path is the ``route``). The rover drives on the ground (``d = 0``); its camera and
collision sphere ride at the street camera's eye height. The city is read at frame 0 (a snapshot: its cars
stand where they are, parked; one on the start or the goal is towed away); flat surfaces (ground, roads,
kerb-high sidewalks, areas: top below :data:`FLAT`) are driven on, everything else (buildings, cars, trees,
poles, benches) is an obstacle.

Time. Moving scenes (dodge throws) are read at the scene frame ``floor(t * fps)``, clamped to the
last frame (the clearance also at every frame time between two control ticks); static scenes (forest) are the same at
every frame, so one collision world serves all.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from worldgen.collision import CollisionWorld
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.scene import Camera, Scene
from worldgen.tasks.masks import task_frame

from .agents import Goal


def trimesh_bounds_world(bounds: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """The 8 corners of an axis-aligned box ``bounds`` (2, 3) under ``pose``, world (8, 3)."""
    corners = np.array([[bounds[i][0], bounds[j][1], bounds[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return corners @ pose[:3, :3].T + pose[:3, 3]


def camera_pose(position: np.ndarray, yaw_world: float) -> np.ndarray:
    """Camera-to-world of a level camera at ``position`` heading ``yaw_world`` (about +z from +x)."""
    c, s = math.cos(yaw_world), math.sin(yaw_world)
    P = np.eye(4)
    P[:3, 0] = (s, -c, 0.0)  # right
    P[:3, 1] = (0.0, 0.0, -1.0)  # down
    P[:3, 2] = (c, s, 0.0)  # forward
    P[:3, 3] = position
    return P


KINDS = ("forest", "dodge", "gap", "street")
CAR_RADIUS = 0.3  # metres: the car's collision sphere (a small car robot; thesis 5.3.1.1)
GOAL_RADIUS = 1.0  # metres (horizontal) from the street goal that count as reaching it
START_MARGIN = 0.5  # metres of free room around the car at its start and its goal
FLAT = 0.2  # metres: objects whose top lies lower are the street's surface, driven on
MAX_EYE_HEIGHT = 3.0  # metres: a street camera higher than this is not a car's (another city preset)


class TaskWorld:
    """One generated task scene (forest, dodge, gap or a city street) with its start, goal and robot radius."""

    def __init__(self, scene: Scene, seen_renderer=None):
        task = scene.task
        kind = getattr(task, "kind", None) or ("street" if "road" in (scene.class_names or ()) else None)
        if kind not in KINDS:
            raise ValueError(f"flybench: scene {scene.index} is a {kind!r} scene; the loop flies {', '.join(KINDS)}")
        self.scene, self.kind = scene, kind
        self.wall_far = None
        self.ride_height = 0.0  # the car's camera above its wheels (NED d = 0 on the ground)
        self.route = None
        if kind == "street":
            route = np.stack([P[:3, 3] for P in scene.cameras[0].poses])
            if route[0, 2] > MAX_EYE_HEIGHT or len(route) < 2 or np.linalg.norm(route[-1] - route[0]) < 2 * GOAL_RADIUS:
                raise ValueError(
                    "generator.city.camera.preset: the car's street task needs the 'street' preset "
                    f"(eye height <= {MAX_EYE_HEIGHT:g} m) driving >= {2 * GOAL_RADIUS:g} m "
                    f"(speed * (frames - 1) / fps); scene {scene.index}'s camera starts at "
                    f"z = {route[0, 2]:.2f} m and moves {np.linalg.norm(route[-1] - route[0]):.2f} m"
                )
            self.route, self.start, self.goal = route, route[0].copy(), route[-1].copy()
            self.robot_radius, self.ride_height = CAR_RADIUS, float(route[0, 2])
            self.exclude = tuple(
                o.instance_id
                for o in scene.objects
                if trimesh_bounds_world(o.mesh.bounds, o.poses[0])[:, 2].max() < FLAT
            )
            # a car parked where the rover starts or where its goal is is towed away (from the render too):
            # every start is free and every goal reachable (the route runs down the lane the cars park in)
            for point in (self.start, self.goal):
                d, ids = CollisionWorld.from_scene(scene, 0, exclude=self.exclude).nearest(
                    point, CAR_RADIUS + START_MARGIN
                )
                while d[0] <= 0:
                    scene = dataclasses.replace(scene, objects=[o for o in scene.objects if o.instance_id != ids[0]])
                    self.scene = scene
                    d, ids = CollisionWorld.from_scene(scene, 0, exclude=self.exclude).nearest(
                        point, CAR_RADIUS + START_MARGIN
                    )
            self.movers = ()
            forward = scene.cameras[0].poses[0][:3, 2]
            self.start_yaw = math.atan2(forward[1], forward[0])  # along the road
        elif kind == "gap":
            self.start = np.asarray(task.start, np.float64)
            self.goal = np.asarray(task.goal, np.float64)  # the widest hole's safest point (any hole will do)
            self.robot_radius = float(task.robot_radius)
            self.exclude: tuple[int, ...] = ()  # the floor, both walls and the holes' rims all count
            self.movers = ()
            heading = -np.asarray(task.wall_normal, np.float64)
            self.start_yaw = math.atan2(heading[1], heading[0])  # facing the wall
            wall = next(o for o in scene.objects if o.instance_id == task.wall_id)
            corners = trimesh_bounds_world(wall.mesh.bounds, wall.poses[0])
            n = np.asarray(task.wall_normal, np.float64)
            self.wall_far = float(-(corners @ n).min() + np.dot(n, task.wall_origin))  # depth of the back face
        elif kind == "forest":
            self.start = np.asarray(task.start, np.float64)
            self.goal = np.asarray(task.goal, np.float64)
            self.robot_radius = float(task.robot_radius)
            self.exclude = (int(task.ground_id),)  # flying at height: the ground is not an obstacle
            self.movers: tuple[int, ...] = ()
            self.start_yaw = math.atan2(self.goal[1] - self.start[1], self.goal[0] - self.start[0])
        else:
            self.start = np.asarray(task.hover_position, np.float64)
            self.goal = None  # dodge: survive until the scene ends
            self.robot_radius = float(task.body_radius)
            self.exclude = (1, 2)  # ground and backdrop: only the throws can hit the hovering robot
            self.movers = tuple(int(t.instance_id) for t in task.throws)
            forward = scene.cameras[0].poses[0][:3, 2]
            self.start_yaw = math.atan2(forward[1], forward[0])  # facing where the scene's camera looks
        self.duration = (scene.frames - 1) / scene.fps if kind == "dodge" else None
        self.renderer = RaycastRenderer()  # the exact truth: scoring, the stored depth
        self.seen_renderer = seen_renderer or self.renderer  # what the perception sees (Cycles when asked)
        self._worlds: dict[int, CollisionWorld] = {}

    def frame_at(self, t: float) -> int:
        if self.kind in ("forest", "street"):
            return 0
        return min(self.scene.frames - 1, max(0, int(math.floor(t * self.scene.fps))))

    def to_world(self, pos_ned, yaw_ned: float) -> tuple[np.ndarray, float]:
        n, e, d = pos_ned
        return np.array([self.start[0] + n, self.start[1] - e, self.ride_height - d]), -yaw_ned

    @property
    def vehicle(self) -> str:
        """mavdeploy's simulated vehicle for the task: the car on the street, else the copter."""
        return "car" if self.kind == "street" else "copter"

    def start_ned(self) -> tuple[tuple[float, float, float], float]:
        """The vehicle's initial NED position and yaw: at the start (the car on the ground), facing the task."""
        return (0.0, 0.0, self.ride_height - float(self.start[2])), -self.start_yaw

    def view(self, pose: np.ndarray, t: float, camera: Camera | None = None) -> Scene:
        """The scene at time ``t`` as one frame, seen by the vehicle's camera at ``pose`` (the scene's
        first camera's intrinsics, or ``camera``'s: another camera of the vehicle's rig at the same pose)."""
        f = self.frame_at(t)
        s, cam = self.scene, camera or self.scene.cameras[0]
        objects = [
            dataclasses.replace(
                o, poses=o.poses[f : f + 1], visible=None if o.visible is None else o.visible[f : f + 1]
            )
            for o in s.objects
        ]
        camera = dataclasses.replace(cam, poses=pose[None], K_frames=None, K=cam.intrinsics(f if camera is None else 0))
        return dataclasses.replace(s, frames=1, objects=objects, cameras=[camera])

    #: what the loop renders besides the perception's needs: depth (kept in the shard) and, for the
    #: forest's ideal safe point, instance ids
    @property
    def truth_modalities(self) -> tuple[str, ...]:
        return ("depth",) if self.kind in ("dodge", "street") else ("depth", "instance")

    def ideal_safe_point(self, pose: np.ndarray, t: float, frame: dict) -> np.ndarray:
        """The task's ideal safe point (docs/FORMAT.md "Task scenes") in this view; NaN where undefined."""
        if self.kind in ("dodge", "street"):  # no ideal safe point defined (docs/FORMAT.md "Task scenes")
            return np.full(2, np.nan)
        out = task_frame(self.view(pose, t), 0, 0, frame["depth"], frame["instance"])
        return np.asarray(out.get("safe_point", np.full(2, np.nan)), np.float64)

    def render(
        self, pose: np.ndarray, t: float, modalities=("depth",), camera: Camera | None = None, seen: bool = False
    ) -> dict[str, np.ndarray]:
        """The frame at ``pose`` and time ``t``: by the exact ray caster, or with ``seen`` by the renderer
        the perception looks through."""
        renderer = self.seen_renderer if seen else self.renderer
        return renderer.render(self.view(pose, t, camera), 0, set(modalities))[0]

    def clearance(self, position: np.ndarray, t: float) -> tuple[float, int]:
        """(signed distance of the robot sphere to the nearest obstacle, that obstacle's instance id)."""
        f = self.frame_at(t)
        if f not in self._worlds:
            self._worlds[f] = CollisionWorld.from_scene(self.scene, f, exclude=self.exclude)
        d, ids = self._worlds[f].nearest(position, self.robot_radius)
        return float(d[0]), int(ids[0])

    def clearance_over(self, p0: np.ndarray, p1: np.ndarray, t0: float, t1: float) -> tuple[float, int]:
        """The smallest clearance on the step from (p0, t0) to (p1, t1): at t1 and, in moving scenes, at
        every scene frame time in between (the scene's obstacles are known at its frames; the vehicle's
        position is interpolated linearly), so a throw cannot pass between two control ticks unseen."""
        best = self.clearance(p1, t1)
        if self.movers and t1 > t0:
            fps = self.scene.fps
            for f in range(int(math.floor(t0 * fps)) + 1, int(math.ceil(t1 * fps))):
                a = (f / fps - t0) / (t1 - t0)
                c = self.clearance((1 - a) * p0 + a * p1, f / fps)
                if c[0] < best[0]:
                    best = c
        return best

    def goal_pixel(self, pose: np.ndarray, camera: Camera | None = None) -> np.ndarray:
        """Where the goal projects into the image (the image centre when there is no goal or it is behind)."""
        cam = camera or self.scene.cameras[0]
        centre = np.array([cam.width / 2, cam.height / 2])
        if self.goal is None:
            return centre
        p = np.linalg.inv(pose) @ np.append(self.goal, 1.0)
        if p[2] <= 1e-6:
            return centre
        uv = (cam.K @ (p[:3] / p[2]))[:2]
        return np.clip(uv, [0, 0], [cam.width, cam.height])

    def goal_seen(self, pose: np.ndarray, camera: Camera | None = None) -> Goal:
        """The goal as the policy sees it from ``pose`` (the vehicle's odometry at the frame): its pixel
        (:meth:`goal_pixel`), its position in the camera's frame, the camera's intrinsics and ``pose``."""
        cam = camera or self.scene.cameras[0]
        position = None if self.goal is None else (np.linalg.inv(pose) @ np.append(self.goal, 1.0))[:3]
        return Goal(self.goal_pixel(pose, camera), position, np.asarray(cam.K, np.float64), pose)

    def crossing(self, p0: np.ndarray, p1: np.ndarray) -> bool | None:
        """Gap: whether the step from ``p0`` to ``p1`` crosses the wall's face plane inside the wall's
        outline (True) or beside it (False); None when it does not cross (and in other tasks)."""
        if self.kind != "gap":
            return None
        task = self.scene.task
        n = np.asarray(task.wall_normal, np.float64)
        a, b = np.dot(n, p0 - task.wall_origin), np.dot(n, p1 - task.wall_origin)
        if not a > 0 >= b:
            return None
        u, v = np.asarray(task.wall_axes, np.float64) @ (p0 + (p1 - p0) * (a / (a - b)) - task.wall_origin)
        hw, hh = task.wall_half_size
        return bool(abs(u) < hw and abs(v) < hh)

    def finished(self, position: np.ndarray, crossed: bool | None) -> str | None:
        """The outcome the episode ends with at ``position``, None while it goes on.

        Forest: ``"goal"`` past the goal's plane (x >= goal x). Gap: once the robot sphere is wholly
        behind the wall's back face, ``"goal"`` if the path crossed the face plane inside the wall's
        outline (``crossed``, from :meth:`crossing`) — without contact, which ends the episode first, so
        through a hole — and ``"around"`` if it went past the wall's edge. Street: ``"goal"`` within
        :data:`GOAL_RADIUS` (horizontally) of the goal. Dodge has no goal."""
        if self.kind == "street":
            return "goal" if np.hypot(*(position[:2] - self.goal[:2])) <= GOAL_RADIUS else None
        if self.kind == "forest":
            return "goal" if position[0] >= self.goal[0] else None
        if self.kind != "gap":
            return None
        task = self.scene.task
        behind = -float(np.dot(task.wall_normal, position - task.wall_origin))
        if behind < self.wall_far + self.robot_radius:
            return None
        return "goal" if crossed else "around"
