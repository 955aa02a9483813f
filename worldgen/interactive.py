"""An interactive object pile: a Gymnasium environment a robot can look at, move in and nudge.

``PileEnv.reset(seed)`` drops a seeded pile of one of the thesis's Table 3.1 sequences
(:data:`SEQUENCES`) onto a table with Bullet and lets it settle; ``step(action)`` either moves the
camera (active perception) or nudges the pile (interactive perception) and re-renders with the exact
ray-cast path (the image by Cycles with ``renderer="cycles"``, ``samples`` per pixel, the ground truth
still by the exact ray-cast path). Actions are dicts:

- ``{"kind": "move", "move": (dx, dy, dz)}``: translate the camera by metres in its own (OpenCV)
  frame, still looking at the table centre;
- ``{"kind": "nudge", "point": (u, v), "direction": (du, dv), "length": L}``: the tool starts at image
  point (u, v) and sweeps L pixels along the image direction (du, dv). The first object pixel on that
  segment is the contact; the remaining length, measured on the horizontal plane through the contact
  point, is how far the object should slide. The push is a Bullet impulse (as the specs' scripted
  ``pushes``) at the contact point lifted to the body's centre-of-mass height (a slide, not a topple),
  of magnitude ``m * sqrt(2 mu g d)`` (the speed that friction ``mu`` stops after ``d`` metres); the
  world then runs until every body has settled (or ``settle_timeout``).

The observation is what the robot sees: the shaded RGB image (H x W x 3 uint8) or, with
``monochrome=True`` (the thesis's M021 camera), its luma (H x W uint8). ``info`` carries the ground
truth of the new frame and of the motion since the previous one: ``instance`` (ids; 0 background, 1
the table, objects 2..), ``objects`` (ids of the pile's objects: a glued compound is ONE id),
``flow`` (H x W x 2 forward flow previous -> new frame, pixels) with ``flow_valid``, ``flow_all``
(the same motion for every surface pixel, visible at the new frame or not) with ``occluded`` (lands in
view in front of the camera but hidden), ``depth``,
``poses`` {id: 4x4 world pose}, ``camera_pose`` and ``K``, and for a nudge ``contact`` (pixel, id,
world point, impulse; None when the sweep met no object).

``env.frames`` logs every frame since the reset with the action that led to it; an episode is written
as one dataset shard from that log (:mod:`worldgen.interactive_shards`, re-exported here) and
replayed from its seed and actions (:func:`replay`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from .assets import load_source
from .physics import PhysicsSettings, RigidBody, World
from .renderers.raycast import RaycastRenderer
from .scene import Camera, Light, Material, Scene, SceneObject
from .transforms import look_at, pose_matrix

GROUND_ID = 1
FIRST_OBJECT_ID = 2
GRAVITY = 9.81


@dataclass(frozen=True)
class Sequence:
    """A pile recipe after Table 3.1: ``count`` objects (inclusive range) drawn from library families."""

    name: str
    families: tuple[str, ...]
    count: tuple[int, int]
    size: tuple[float, float]  # longest side, metres
    glue: float = 0.0  # probability that an object is glued to the next one drawn (one rigid compound)
    # Every object collides as its convex hull (Bullet), a glued compound as the hull of both pieces, and is
    # drawn in the first piece's colour (the ray-cast shading has one base colour per object).


SEQUENCES = {
    "grassmoss": Sequence("grassmoss", ("moss", "grass"), (5, 8), (0.05, 0.08)),
    "rocks": Sequence("rocks", ("rock",), (5, 7), (0.05, 0.08)),
    "ycb": Sequence("ycb", ("mug", "cup", "bowl", "bottle", "can", "box", "block"), (5, 9), (0.05, 0.09)),
    "ycb_attached": Sequence(
        "ycb_attached", ("mug", "cup", "bowl", "bottle", "can", "box", "block"), (4, 8), (0.05, 0.08), glue=0.35
    ),
}
THESIS_NAMES = {"grassmoss": "GrassMoss", "rocks": "Rocks", "ycb": "YCB", "ycb_attached": "YCB-attached"}


def sequence(name: str) -> Sequence:
    if name not in SEQUENCES:
        raise ValueError(f"unknown pile sequence {name!r} (expected one of: {', '.join(SEQUENCES)})")
    return SEQUENCES[name]


def _part(family: str, variant: int, size: float, rng: np.random.Generator) -> tuple[trimesh.Trimesh, tuple]:
    asset = load_source(f"library:{family}:{variant + 1}", Path("/"))[variant]
    mesh = asset.mesh
    mesh.apply_scale(size)
    mesh.apply_transform(pose_matrix((0, 0, 0), Rotation.random(random_state=rng)))
    return mesh, tuple(asset.base_color)


def _glue(a: trimesh.Trimesh, b: trimesh.Trimesh) -> trimesh.Trimesh:
    """b placed against a's +x side (overlapping by 10 % of the smaller width) as one mesh about its centroid."""
    overlap = 0.1 * min(a.extents[0], b.extents[0])
    shift = a.bounds[1, 0] - b.bounds[0, 0] - overlap
    b = b.copy()
    b.apply_translation((shift, a.centroid[1] - b.centroid[1], a.centroid[2] - b.centroid[2]))
    out = trimesh.util.concatenate([a, b])
    out.apply_translation(-out.centroid)
    return out


@dataclass
class PileObject:
    id: int
    name: str
    mesh: trimesh.Trimesh
    color: tuple
    mass: float
    parts: int  # 1, or the number of glued pieces


def build_pile(seq: Sequence, rng: np.random.Generator) -> list[PileObject]:
    """The objects of one episode (glued compounds merged), not yet placed."""
    n = int(rng.integers(seq.count[0], seq.count[1] + 1))
    out: list[PileObject] = []
    while len(out) < n:
        family = seq.families[int(rng.integers(len(seq.families)))]
        mesh, color = _part(family, int(rng.integers(8)), float(rng.uniform(*seq.size)), rng)
        parts, name = 1, family
        if seq.glue and len(out) < n and rng.uniform() < seq.glue:
            other = seq.families[int(rng.integers(len(seq.families)))]
            mesh = _glue(mesh, _part(other, int(rng.integers(8)), float(rng.uniform(*seq.size)), rng)[0])
            parts, name = 2, f"{family}+{other}"
        else:
            mesh.apply_translation(-mesh.centroid)
        volume = mesh.convex_hull.volume
        out.append(PileObject(FIRST_OBJECT_ID + len(out), f"{name}_{len(out)}", mesh, color, 400.0 * volume, parts))
    return out


class PileEnv(gym.Env):
    """A seeded table-top pile with a movable camera and a nudging tool (module docstring)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        sequence_name: str = "rocks",
        resolution: tuple[int, int] = (160, 120),
        fov: float = 55.0,
        monochrome: bool = False,
        count: tuple[int, int] | None = None,
        spread: float = 0.07,
        camera_eye: tuple = (0.0, -0.22, 0.38),
        friction: float = 0.6,
        settle_timeout: float = 4.0,
        timestep: float = 1 / 240,
        renderer: str = "raycast",
        samples: int = 8,
    ):
        if renderer not in ("raycast", "cycles"):
            raise ValueError(f"renderer: expected 'raycast' or 'cycles', got {renderer!r}")
        if int(samples) < 1:
            raise ValueError(f"samples: need at least 1, got {samples}")
        seq = sequence(sequence_name)
        if count is not None:
            if not 1 <= count[0] <= count[1]:
                raise ValueError(f"count: need 1 <= low <= high, got {count}")
            seq = Sequence(seq.name, seq.families, tuple(count), seq.size, seq.glue)
        self.seq = seq
        self.width, self.height = int(resolution[0]), int(resolution[1])
        if self.width < 8 or self.height < 8:
            raise ValueError(f"resolution: need at least 8x8, got {resolution}")
        f = 0.5 * self.width / math.tan(math.radians(fov) / 2)
        self.K = np.array([[f, 0, self.width / 2], [0, f, self.height / 2], [0, 0, 1.0]])
        self.fov = float(fov)
        self.monochrome, self.spread, self.friction = monochrome, spread, friction
        self.eye0 = np.asarray(camera_eye, dtype=np.float64)
        self.settle_timeout, self.timestep = settle_timeout, timestep
        shape = (self.height, self.width) if monochrome else (self.height, self.width, 3)
        self.observation_space = gym.spaces.Box(0, 255, shape, np.uint8)
        self.action_space = gym.spaces.Dict(
            {
                "kind": gym.spaces.Discrete(2),  # 0 move, 1 nudge ("move"/"nudge" also accepted)
                "move": gym.spaces.Box(-1.0, 1.0, (3,), np.float64),
                "point": gym.spaces.Box(0.0, float(max(self.width, self.height)), (2,), np.float64),
                "direction": gym.spaces.Box(-1.0, 1.0, (2,), np.float64),
                "length": gym.spaces.Box(0.0, float(self.width + self.height), (1,), np.float64),
            }
        )
        self.renderer = RaycastRenderer()  # ground truth always (and the image unless Cycles is asked for)
        self.renderer_name, self.samples = renderer, int(samples)
        self.photoreal = None
        if renderer == "cycles":
            from .renderers.cycles import CyclesRenderer, CyclesSettings

            self.photoreal = CyclesRenderer(CyclesSettings(samples=self.samples))
        self.world: World | None = None
        self.objects: list[PileObject] = []
        self.frames: list[dict] = []  # every frame since reset (see _logged)
        self.seed: int | None = None

    # -- episode ---------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.close()
        rng = self.np_random
        self.objects = build_pile(self.seq, rng)
        self.world = World(PhysicsSettings(gravity=(0.0, 0.0, -GRAVITY), timestep=self.timestep))
        ground = trimesh.creation.box(extents=(1.0, 1.0, 0.1))
        self.ground_mesh = ground
        self.world.add(
            RigidBody(
                mesh=ground, pose=pose_matrix((0, 0, -0.05)), dynamic=False, friction=self.friction, restitution=0.0
            )
        )
        z = 0.0
        for obj in self.objects:  # stacked drops: each starts above the ones before
            r = float(np.linalg.norm(obj.mesh.vertices, axis=1).max())
            a, rad = rng.uniform(0, 2 * math.pi), self.spread * math.sqrt(rng.uniform())
            z = max(z, r) + 0.005
            self.world.add(
                RigidBody(
                    mesh=obj.mesh,
                    pose=pose_matrix((rad * math.cos(a), rad * math.sin(a), z)),
                    mass=obj.mass,
                    friction=self.friction,
                    restitution=0.05,
                    collision="convex_hull",
                    rolling_friction=1e-3,
                    angular_damping=0.2,
                    linear_damping=0.05,
                )
            )
            z += 2 * r
        self.settled = self._settle(self.settle_timeout + 4.0)
        self.camera_pose = look_at(self.eye0, (0.0, 0.0, 0.02))
        self.steps = 0
        self._poses = self._body_poses()
        frame = self._render(self._poses, self._poses, self.camera_pose, self.camera_pose)
        self.last = frame
        self.seed = seed
        self.frames = [self._logged(frame, {"kind": "reset", "seed": seed})]
        return self._observe(frame), self._info(frame, None)

    def step(self, action: dict):
        if self.world is None:
            raise RuntimeError("PileEnv.step before reset")
        kind = action.get("kind")
        kind = {0: "move", 1: "nudge"}.get(kind, kind) if not isinstance(kind, str) else kind
        before, cam_before = self._poses, self.camera_pose
        contact = None
        if kind == "move":
            d = np.asarray(action["move"], dtype=np.float64).reshape(3)
            eye = cam_before[:3, 3] + cam_before[:3, :3] @ d
            self.camera_pose = look_at(eye, (0.0, 0.0, 0.02))
        elif kind == "nudge":
            contact = self._nudge(action)
            if contact is not None:  # a sweep over empty table leaves the world as it was
                self.settled = self._settle(self.settle_timeout)
        else:
            raise ValueError(f"action.kind: expected 'move' or 'nudge', got {kind!r}")
        self.steps += 1
        self._poses = self._body_poses()
        frame = self._render(before, self._poses, cam_before, self.camera_pose)
        self.last = frame
        self.frames[-1].update(flow_fw=frame["flow"], flow_fw_valid=frame["flow_valid"])
        self.frames.append(self._logged(frame, dict(action, kind=kind)))
        info = self._info(frame, contact)
        return self._observe(frame), 0.0, False, False, info

    def config(self) -> dict:
        """The constructor's arguments: with the seed and the actions they replay an episode (:func:`replay`)."""
        return dict(
            sequence_name=self.seq.name,
            resolution=[self.width, self.height],
            fov=self.fov,
            monochrome=self.monochrome,
            count=list(self.seq.count),
            spread=self.spread,
            camera_eye=self.eye0.tolist(),
            friction=self.friction,
            settle_timeout=self.settle_timeout,
            timestep=self.timestep,
            renderer=self.renderer_name,
            samples=self.samples,
        )

    def _logged(self, frame: dict, action: dict) -> dict:
        """One entry of ``self.frames``: what the episode's shard holds of this frame (its flow to the next
        frame is filled in by the next step; the last frame's stays zero and invalid)."""
        h, w = self.height, self.width
        return dict(
            action=action,
            rgb=np.asarray(frame["rgb"], np.float32),
            instance=frame["instance"],
            depth=np.asarray(frame["depth"], np.float32),
            camera_pose=self.camera_pose.copy(),
            poses={k: v.copy() for k, v in self._poses.items()},
            flow_fw=np.zeros((h, w, 2), np.float32),
            flow_fw_valid=np.zeros((h, w), bool),
        )

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None

    # -- physics ---------------------------------------------------------------------------------
    def _body_index(self, oid: int) -> int:
        return oid - GROUND_ID  # body 0 is the ground (id 1), object id k is body k - 1

    def _body_poses(self) -> dict[int, np.ndarray]:
        return {o.id: self.world.pose(self._body_index(o.id)) for o in self.objects}

    def _settle(self, timeout: float) -> bool:
        hold = int(round(0.15 / self.timestep))
        calm = 0
        for _ in range(int(round(timeout / self.timestep))):
            self.world.step()
            calm = calm + 1 if self.world.settled(0.01, 0.1) else 0
            if calm >= hold:
                return True
        return False

    def _ray(self, u: float, v: float) -> np.ndarray:
        d = np.linalg.solve(self.K, [u, v, 1.0])
        return self.camera_pose[:3, :3] @ d

    def _nudge(self, action: dict) -> dict | None:
        u0, v0 = (float(x) for x in np.asarray(action["point"]).reshape(2))
        du, dv = (float(x) for x in np.asarray(action["direction"]).reshape(2))
        length = float(np.asarray(action["length"]).reshape(-1)[0])
        norm = math.hypot(du, dv)
        if not norm > 0 or not length > 0:
            raise ValueError("nudge: direction must be non-zero and length > 0")
        du, dv = du / norm, dv / norm
        inst, depth = self.last["instance"], self.last["depth"]
        ids = {o.id for o in self.objects}
        for s in np.arange(0.0, length, 0.5):  # the sweep: first object pixel on the segment
            j, i = int(math.floor(u0 + s * du)), int(math.floor(v0 + s * dv))
            if not (0 <= i < self.height and 0 <= j < self.width):
                return None
            if int(inst[i, j]) in ids:
                break
        else:
            return None
        oid = int(inst[i, j])
        u, v = j + 0.5, i + 0.5
        eye = self.camera_pose[:3, 3]
        ray = self._ray(u, v)
        p = eye + ray * float(depth[i, j])  # depth is z in the camera frame; ray has unit z
        ray2 = self._ray(u + du, v + dv)
        if abs(ray2[2]) < 1e-9:
            return None
        p2 = eye + ray2 * (p[2] - eye[2]) / ray2[2]  # on the horizontal plane through p
        step = p2 - p
        step[2] = 0.0
        metres_per_px = float(np.linalg.norm(step))
        if metres_per_px == 0:
            return None
        direction = step / metres_per_px
        slide = (length - s) * metres_per_px
        b = self._body_index(oid)
        mass = self.world.bodies[b].mass
        mu = self.friction * self.friction  # Bullet multiplies the two bodies' frictions
        impulse = direction * mass * math.sqrt(2 * mu * GRAVITY * slide)
        com = self.world.pose(b) @ np.append(self.world.bodies[b].mesh.center_mass, 1.0)
        at = np.array([p[0], p[1], com[2]])
        self.world.apply_impulse(b, impulse, at)
        return dict(pixel=(u, v), id=oid, point=p, impulse=impulse, slide=slide)

    # -- rendering -------------------------------------------------------------------------------
    def _scene(self, before: dict, after: dict, cam0: np.ndarray, cam1: np.ndarray) -> Scene:
        ground = SceneObject(
            "table",
            self.ground_mesh,
            np.stack([pose_matrix((0, 0, -0.05))] * 2),
            GROUND_ID,
            1,
            Material("table", (0.55, 0.5, 0.45), 0.9),
        )
        objs = [ground] + [
            SceneObject(
                o.name,
                o.mesh,
                np.stack([before[o.id], after[o.id]]),
                o.id,
                2,
                Material(o.name, o.color),
                dynamic=True,
                smooth=True,
            )
            for o in self.objects
        ]
        cam = Camera("camera", self.width, self.height, self.K, np.stack([cam0, cam1]))
        sun = Light("sun", direction=(0.3, 0.4, -1.0), power=3.0)
        return Scene(
            index=0,
            seed=0,
            fps=30.0,
            frames=2,
            objects=objs,
            cameras=[cam],
            lights=[sun],
            class_names=["background", "table", "object"],
            background_color=(0.1, 0.1, 0.12),
        )

    def _render(self, before, after, cam0, cam1) -> dict:
        f0, f1 = self.renderer.render(
            self._scene(before, after, cam0, cam1), 0, {"rgb", "instance", "depth", "flow_fw"}
        )
        flow_all, in_view = self._reproject(f0["depth"], f0["instance"], before, after, cam0, cam1)
        rgb = f1["rgb"]
        if self.photoreal is not None:  # the new frame alone, as Cycles sees it; the ground truth stays exact
            one = self._scene(after, after, cam1, cam1)
            one = dataclasses.replace(
                one,
                frames=1,
                cameras=[dataclasses.replace(one.cameras[0], poses=one.cameras[0].poses[1:])],
                objects=[dataclasses.replace(o, poses=o.poses[1:]) for o in one.objects],
            )
            rgb = self.photoreal.render(one, 0, {"rgb"})[0]["rgb"]
        return dict(
            rgb=rgb,
            instance=f1["instance"].astype(np.int32),
            depth=f1["depth"],
            flow=f0["flow_fw"],
            flow_valid=f0["flow_fw_valid"],
            prev_instance=f0["instance"].astype(np.int32),
            flow_all=flow_all,
            occluded=in_view & ~f0["flow_fw_valid"],
        )

    def _reproject(self, depth, instance, before, after, cam0, cam1) -> tuple[np.ndarray, np.ndarray]:
        """Flow of every surface pixel whether or not it stays visible, and whether it lands in view.

        The rendered ``flow_fw`` is defined only where the point stays visible; the occlusion mask
        (in view, in front, yet not visible) needs the motion of the others too.
        """
        h, w = depth.shape
        ys, xs = np.mgrid[0:h, 0:w]
        uv1 = np.stack([xs + 0.5, ys + 0.5, np.ones((h, w))], -1)
        d = np.where(np.isfinite(depth), depth, 0.0)
        cam_pts = (uv1 @ np.linalg.inv(self.K).T) * d[..., None]
        world = cam_pts @ cam0[:3, :3].T + cam0[:3, 3]
        moved = world.copy()
        for oid, T0 in before.items():
            sel = instance == oid
            if sel.any():
                M = after[oid] @ np.linalg.inv(T0)
                moved[sel] = world[sel] @ M[:3, :3].T + M[:3, 3]
        inv1 = np.linalg.inv(cam1)
        c = moved @ inv1[:3, :3].T + inv1[:3, 3]
        z = c[..., 2]
        front = (z > 1e-9) & np.isfinite(depth) & (instance > 0)
        zs = np.where(front, z, 1.0)
        u = self.K[0, 0] * c[..., 0] / zs + self.K[0, 2]
        v = self.K[1, 1] * c[..., 1] / zs + self.K[1, 2]
        flow = np.stack([u - uv1[..., 0], v - uv1[..., 1]], -1)
        flow[~front] = 0.0
        return flow, front & (u >= 0) & (u < w) & (v >= 0) & (v < h)

    def _observe(self, frame: dict) -> np.ndarray:
        rgb = np.clip(np.asarray(frame["rgb"], dtype=np.float64), 0, 1)
        srgb = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * rgb ** (1 / 2.4) - 0.055)
        if self.monochrome:
            srgb = srgb @ np.array([0.2126, 0.7152, 0.0722])
        return np.round(srgb * 255).astype(np.uint8)

    def _info(self, frame: dict, contact) -> dict:
        return dict(
            instance=frame["instance"],
            prev_instance=frame["prev_instance"],
            objects=[o.id for o in self.objects],
            parts={o.id: o.parts for o in self.objects},
            flow=np.asarray(frame["flow"], dtype=np.float64),
            flow_valid=frame["flow_valid"],
            flow_all=frame["flow_all"],
            occluded=frame["occluded"],
            depth=frame["depth"],
            poses={k: v.copy() for k, v in self._poses.items()},
            camera_pose=self.camera_pose.copy(),
            K=self.K.copy(),
            contact=contact,
            settled=self.settled,
            step=self.steps,
        )


def replay(config: dict, seed: int, actions: list[dict]) -> PileEnv:
    """A new environment (``config`` as from :meth:`PileEnv.config`) reset to ``seed`` and stepped through
    ``actions`` (a recorded episode's, the reset excluded); its ``frames`` are the episode's again."""
    env = PileEnv(
        **dict(
            config,
            resolution=tuple(config["resolution"]),
            count=tuple(config["count"]),
            camera_eye=tuple(config["camera_eye"]),
        )
    )
    env.reset(seed=seed)
    for a in actions:
        env.step(a)
    return env


# re-exported (imported last: interactive_shards imports PileEnv from here)
from .interactive_shards import open_episodes as open_episodes  # noqa: E402
from .interactive_shards import read_episode as read_episode  # noqa: E402
from .interactive_shards import write_episode as write_episode  # noqa: E402
