"""Deterministic rigid-body simulation with Bullet (pybullet, headless DIRECT).

Each :class:`World` owns a private physics client (always disconnected), so simulations are
independent within one process and across worker processes, and the same input gives
bit-identical poses. One Bullet step advances ``timestep`` seconds in ``substeps`` internal
steps, exactly as the spec says; frames are sampled on whole steps, so recorded times are exact.

Beyond gravity a simulation may have force fields (:mod:`worldgen.forcefields`, evaluated once
per step and held over its substeps), scripted impulses (:class:`Push`), kinematic bodies that
follow a path (``RigidBody.path``: pushers for nudging experiments), and may start recording
only once every dynamic body has settled (:class:`Settle`). :func:`run` takes an ``on_step``
hook that may add or remove bodies mid-run (fragmentation does).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from .cache import cache_dir, content_key, write_atomic
from .forcefields import BodyState, total_force
from .transforms import invert, pose_matrix

COLLISION_SHAPES = ("convex_hull", "convex_decomposition", "mesh", "box", "sphere", "cylinder")
HULL_MARGIN = 0.001  # metres: Bullet's default margin around convex-hull (and decomposed) shapes, outside the mesh


def _import_pybullet():
    """Import pybullet with its C-level "build time" banner kept off stderr (clean --quiet runs)."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


pb = _import_pybullet()


@dataclass
class KinematicPath:
    """Piecewise-linear positions of a kinematic body's mesh origin over simulation time (held at the ends)."""

    times: np.ndarray  # (K,) seconds, strictly increasing
    positions: np.ndarray  # (K, 3) world

    def at(self, t: float) -> np.ndarray:
        p = np.asarray(self.positions, dtype=np.float64)
        return np.array([np.interp(t, self.times, p[:, i]) for i in range(3)])


@dataclass
class RigidBody:
    """A rigid mesh. Bullet multiplies the two bodies' restitutions (and frictions) in a contact."""

    mesh: trimesh.Trimesh  # local frame; for dynamic bodies centred at its centre of mass
    pose: np.ndarray  # (4, 4) initial local-to-world
    dynamic: bool = True
    mass: float = 1.0  # kg (ignored for static)
    friction: float = 0.5
    restitution: float = 0.2
    collision: str = "convex_hull"  # one of COLLISION_SHAPES; "mesh" is for static bodies only
    linear_velocity: tuple = (0.0, 0.0, 0.0)  # m/s, world frame
    angular_velocity: tuple = (0.0, 0.0, 0.0)  # rad/s, world frame
    linear_damping: float = 0.0  # Bullet's default 0.04 would spoil free fall
    angular_damping: float = 0.04  # Bullet's default
    rolling_friction: float = 0.0  # Bullet's default; > 0 (e.g. 1e-3) stops spheres rolling forever
    collision_margin: float | None = None  # metres; None keeps Bullet's default for the shape
    path: KinematicPath | None = None  # set: a kinematic body driven along this path (orientation fixed)
    ccd: bool = False  # continuous collision detection (fast projectiles)


@dataclass
class Settle:
    """Recording starts once every dynamic, non-kinematic body has stayed below these speeds for ``hold`` s."""

    speed: float = 0.02  # m/s
    angular_speed: float = 0.2  # rad/s
    hold: float = 0.2  # seconds
    timeout: float = 10.0  # seconds after warmup; recording then starts anyway


@dataclass
class Push:
    """Right after frame ``frame`` is recorded, body ``body`` receives ``impulse`` (N s, world) at ``point``.

    ``point`` is in the body's mesh frame (metres from its centre of mass for dynamic bodies), so
    a spec can aim at a part of an object without knowing where it came to rest.
    """

    frame: int
    body: int
    impulse: tuple
    point: tuple = (0.0, 0.0, 0.0)


@dataclass
class PhysicsSettings:
    gravity: tuple = (0.0, 0.0, -9.81)
    timestep: float = 1 / 240
    substeps: int = 1
    warmup: float = 0.0  # seconds simulated before the first recorded frame
    fields: tuple = ()  # force fields (worldgen.forcefields)
    settle: Settle | None = None  # None: record right after warmup
    pushes: tuple = ()  # Push, in any order


class PhysicsError(ValueError):
    """Invalid simulation input."""


@dataclass
class SimResult:
    poses: np.ndarray  # (bodies, frames, 4, 4); NaN where a body did not exist (added or removed mid-run)
    start_step: int  # step of frame 0 (after warmup and settling)
    settled: bool | None  # None when no settling was asked for
    frame_steps: list[int] = field(default_factory=list)  # simulation step of each frame


class World:
    """A private Bullet world: bodies can be added and removed, stepped with fields and kinematic paths."""

    def __init__(self, settings: PhysicsSettings):
        if not settings.timestep > 0 or int(settings.substeps) < 1:
            raise PhysicsError(f"need timestep > 0 and substeps >= 1, got {settings.timestep}, {settings.substeps}")
        self.settings = settings
        self.dt = float(settings.timestep)
        self.step_count = 0
        self.t0: float | None = None  # simulation time of frame 0, once recording has started
        self.bodies: list[RigidBody] = []
        self.uids: list[int | None] = []  # None once removed
        self._inertial_inv: list[np.ndarray] = []
        self._moments: list[np.ndarray | None] = []
        self._area: list[float] = []
        self.cid = pb.connect(pb.DIRECT)
        if self.cid < 0:
            raise PhysicsError("could not start a pybullet DIRECT client")
        pb.setPhysicsEngineParameter(
            fixedTimeStep=settings.timestep,
            numSubSteps=int(settings.substeps),
            deterministicOverlappingPairs=1,
            physicsClientId=self.cid,
        )
        pb.setGravity(*map(float, settings.gravity), physicsClientId=self.cid)

    def close(self) -> None:
        if self.cid is not None:
            pb.disconnect(physicsClientId=self.cid)
            self.cid = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def time(self) -> float:
        return self.step_count * self.dt

    def since_frame0(self, t: float) -> float:
        """Seconds since frame 0 (the clock of field keys and paths); -inf before recording starts."""
        return -np.inf if self.t0 is None else t - self.t0

    def add(self, body: RigidBody) -> int:
        """Create ``body`` at its pose with its velocities; returns its index in ``self.bodies``."""
        T = _check_body(len(self.bodies), body)
        uid, inertial_inv, moments = _add_body(body, T, self.cid)
        self.bodies.append(body)
        self.uids.append(uid)
        self._inertial_inv.append(inertial_inv)
        self._moments.append(moments)
        self._area.append(float(body.mesh.area) / 4.0)  # mean projected area (Cauchy, convex bodies)
        return len(self.bodies) - 1

    def remove(self, i: int) -> None:
        pb.removeBody(self.uids[i], physicsClientId=self.cid)
        self.uids[i] = None

    def alive(self, i: int) -> bool:
        return self.uids[i] is not None

    def pose(self, i: int) -> np.ndarray:
        """Mesh-to-world pose now (static bodies: exactly their input pose)."""
        b = self.bodies[i]
        if not b.dynamic:
            return np.asarray(b.pose, dtype=np.float64)
        pos, quat = pb.getBasePositionAndOrientation(self.uids[i], physicsClientId=self.cid)
        # Bullet reports the inertial frame; map back to the mesh frame
        return pose_matrix(pos, Rotation.from_quat(quat)) @ self._inertial_inv[i]

    def velocity(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        v, w = pb.getBaseVelocity(self.uids[i], physicsClientId=self.cid)
        return np.array(v), np.array(w)

    def set_velocity(self, i: int, v, w) -> None:
        pb.resetBaseVelocity(self.uids[i], list(map(float, v)), list(map(float, w)), physicsClientId=self.cid)

    def inertia_world(self, i: int) -> np.ndarray:
        _, quat = pb.getBasePositionAndOrientation(self.uids[i], physicsClientId=self.cid)
        R = Rotation.from_quat(quat).as_matrix()
        return R @ np.diag(self._moments[i]) @ R.T

    def apply_impulse(self, i: int, impulse, point_world) -> None:
        """Instantaneous impulse (N s) at a world point: exact velocity change of a rigid body."""
        b = self.bodies[i]
        if not b.dynamic or b.path is not None:
            raise PhysicsError(f"body {i}: only dynamic, non-kinematic bodies can be pushed")
        J = np.asarray(impulse, dtype=np.float64)
        com = np.array(pb.getBasePositionAndOrientation(self.uids[i], physicsClientId=self.cid)[0])
        v, w = self.velocity(i)
        v = v + J / b.mass
        w = w + np.linalg.solve(self.inertia_world(i), np.cross(np.asarray(point_world) - com, J))
        self.set_velocity(i, v, w)

    def contacts(self, i: int, j: int) -> list[tuple]:
        """Bullet's contact points between bodies i and j after the last step: (pos on i, normal j->i, distance, force)."""
        pts = pb.getContactPoints(self.uids[i], self.uids[j], physicsClientId=self.cid)
        return [(np.array(p[5]), np.array(p[7]), float(p[8]), float(p[9])) for p in pts]

    def penetrating(self, i: int, j: int, tolerance: float = 0.0) -> bool:
        """Whether the collision shapes of bodies i and j overlap by more than ``tolerance`` metres now."""
        pts = pb.getClosestPoints(self.uids[i], self.uids[j], 0.0, physicsClientId=self.cid)
        return any(p[8] < -tolerance for p in pts)

    def set_collide(self, i: int, j: int, enable: bool) -> None:
        pb.setCollisionFilterPair(self.uids[i], self.uids[j], -1, -1, int(enable), physicsClientId=self.cid)

    def step(self) -> None:
        """One Bullet step: field forces at the step's start time, kinematic bodies driven, then stepSimulation."""
        t = self.since_frame0(self.time)
        t_next = self.since_frame0(self.time + self.dt)
        live = [i for i, u in enumerate(self.uids) if u is not None and self.bodies[i].dynamic]
        kinematic = [i for i in live if self.bodies[i].path is not None]
        free = [i for i in live if self.bodies[i].path is None]
        if self.settings.fields and free:
            pos = np.empty((len(free), 3))
            vel = np.empty((len(free), 3))
            for n, i in enumerate(free):
                pos[n] = pb.getBasePositionAndOrientation(self.uids[i], physicsClientId=self.cid)[0]
                vel[n] = pb.getBaseVelocity(self.uids[i], physicsClientId=self.cid)[0]
            state = BodyState(pos, vel, np.array([self.bodies[i].mass for i in free], dtype=np.float64),
                              np.array([self._area[i] for i in free]))
            forces = total_force(self.settings.fields, state, t)
            for n, i in enumerate(free):
                if forces[n].any():
                    pb.applyExternalForce(self.uids[i], -1, forces[n].tolist(), pos[n].tolist(), pb.WORLD_FRAME,
                                          physicsClientId=self.cid)
        for i in kinematic:  # move with the path's velocity during the step (contacts see it) ...
            path = self.bodies[i].path
            self.set_velocity(i, (path.at(t_next) - path.at(t)) / self.dt, (0.0, 0.0, 0.0))
        pb.stepSimulation(physicsClientId=self.cid)
        self.step_count += 1
        for i in kinematic:  # ... and end exactly on it, whatever pushed back
            T = np.asarray(self.bodies[i].pose, dtype=np.float64).copy()
            T[:3, 3] = self.bodies[i].path.at(t_next)
            inertial = invert(self._inertial_inv[i])
            W = T @ inertial
            pb.resetBasePositionAndOrientation(self.uids[i], W[:3, 3].tolist(),
                                               Rotation.from_matrix(W[:3, :3]).as_quat().tolist(),
                                               physicsClientId=self.cid)

    def settled(self, speed: float, angular_speed: float) -> bool:
        for i, u in enumerate(self.uids):
            b = self.bodies[i]
            if u is None or not b.dynamic or b.path is not None:
                continue
            v, w = self.velocity(i)
            if np.linalg.norm(v) > speed or np.linalg.norm(w) > angular_speed:
                return False
        return True


def simulate(bodies: list[RigidBody], settings: PhysicsSettings, frames: int, fps: float) -> np.ndarray:
    """(len(bodies), frames, 4, 4) local-to-world poses at t = warmup + k/fps."""
    return run(bodies, settings, frames, fps).poses


def run(bodies: list[RigidBody], settings: PhysicsSettings, frames: int, fps: float, on_step=None) -> SimResult:
    """Simulate and sample ``frames`` frames at ``fps``, after warmup (and settling, if asked for).

    ``on_step(world)`` is called after every step; it may add or remove bodies. Poses of bodies
    added later follow the input ones in the result; frames where a body did not exist are NaN.
    Pushes are applied right after their frame is recorded (a push on a body removed by then does nothing).
    """
    if frames < 0 or not fps > 0:
        raise PhysicsError(f"need frames >= 0 and fps > 0, got frames={frames}, fps={fps}")
    if not settings.timestep > 0 or int(settings.substeps) < 1:
        raise PhysicsError(f"need timestep > 0 and substeps >= 1, got {settings.timestep}, {settings.substeps}")
    per_frame = _whole_steps(1.0 / fps, settings.timestep, "the frame interval 1/fps")
    warmup = _whole_steps(settings.warmup, settings.timestep, "warmup") if settings.warmup else 0
    if per_frame < 1:
        raise PhysicsError("timestep must not exceed the frame interval 1/fps")
    for p in settings.pushes:
        if not (0 <= p.body < len(bodies)) or not bodies[p.body].dynamic or bodies[p.body].path is not None:
            raise PhysicsError(f"push at frame {p.frame}: body {p.body} is not a dynamic, non-kinematic body")
    inputs = [_check_body(i, b) for i, b in enumerate(bodies)]
    recorded: list[list[np.ndarray | None]] = []  # per frame, per body (None: absent)
    frame_steps = []
    settled = None
    with World(settings) as world:
        for b in bodies:
            world.add(b)

        def advance(target: int) -> None:
            while world.step_count < target:
                world.step()
                if on_step is not None:
                    on_step(world)

        advance(warmup)
        if settings.settle is not None:
            s = settings.settle
            hold = max(1, round(s.hold / settings.timestep))
            limit = warmup + round(s.timeout / settings.timestep)
            calm = 0
            while calm < hold and world.step_count < limit:
                advance(world.step_count + 1)
                calm = calm + 1 if world.settled(s.speed, s.angular_speed) else 0
            settled = calm >= hold
        start = world.step_count
        world.t0 = world.time
        pushes = sorted(settings.pushes, key=lambda p: p.frame)
        for k in range(frames):
            advance(start + k * per_frame)
            frame_steps.append(world.step_count)
            row = []
            for i in range(len(world.bodies)):
                if not world.alive(i):
                    row.append(None)
                elif world.step_count == 0 and i < len(inputs):
                    row.append(inputs[i])  # t = 0: the exact input
                else:
                    row.append(world.pose(i))
            recorded.append(row)
            for p in (p for p in pushes if p.frame == k and world.alive(p.body)):  # a removed body: no effect
                world.apply_impulse(p.body, p.impulse, (world.pose(p.body) @ np.append(np.asarray(p.point, float), 1.0))[:3])
        n = len(world.bodies)
    out = np.full((n, frames, 4, 4), np.nan)
    for k, row in enumerate(recorded):
        for i, T in enumerate(row):
            if T is not None:
                out[i, k] = T
    return SimResult(out, start, settled, frame_steps)


def _whole_steps(interval: float, timestep: float, what: str) -> int:
    n = interval / timestep
    steps = round(n)
    if steps < 0 or abs(n - steps) > 1e-9 * max(abs(n), 1.0):
        raise PhysicsError(f"timestep {timestep} must divide {what} ({interval} s) into whole steps")
    return steps


def _check_body(i: int, b: RigidBody) -> np.ndarray:
    T = np.asarray(b.pose, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise PhysicsError(f"body {i}: pose must be a finite 4x4 matrix")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise PhysicsError(f"body {i}: pose must be rigid (rotation + translation, no scale)")
    if b.collision not in COLLISION_SHAPES:
        raise PhysicsError(f"body {i}: unknown collision {b.collision!r} (expected one of: {', '.join(COLLISION_SHAPES)})")
    if b.collision == "mesh" and b.dynamic:
        raise PhysicsError(f"body {i}: collision='mesh' (concave triangle mesh) is only for static bodies")
    if b.dynamic and not b.mass > 0:
        raise PhysicsError(f"body {i}: dynamic bodies need mass > 0, got {b.mass}")
    if b.path is not None and not b.dynamic:
        raise PhysicsError(f"body {i}: a kinematic path needs dynamic=True (static bodies never move)")
    if b.collision_margin is not None and not b.collision_margin >= 0:
        raise PhysicsError(f"body {i}: collision_margin must be >= 0, got {b.collision_margin}")
    if len(b.mesh.faces) == 0:
        raise PhysicsError(f"body {i}: empty mesh")
    return T


def _solid(m: trimesh.Trimesh) -> trimesh.Trimesh:
    """The solid whose inertia a body gets: the mesh when it is closed, else its convex hull."""
    return m if m.is_watertight and m.volume > 0 else m.convex_hull


def _shape(b: RigidBody, cid: int) -> tuple[int, trimesh.Trimesh | None]:
    """Bullet collision shape, plus a mesh of the same solid for the inertia tensor."""
    m = b.mesh
    if b.collision == "box":
        lo, hi = m.bounds
        centre, half = (lo + hi) / 2, (hi - lo) / 2
        sid = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=half.tolist(), collisionFramePosition=centre.tolist(), physicsClientId=cid
        )
        solid = trimesh.creation.box(extents=hi - lo, transform=pose_matrix(centre))
    elif b.collision == "sphere":
        r = float(np.linalg.norm(m.vertices, axis=1).max())
        sid = pb.createCollisionShape(pb.GEOM_SPHERE, radius=r, physicsClientId=cid)
        solid = trimesh.creation.icosphere(subdivisions=3, radius=r)
    elif b.collision == "cylinder":  # along the local z axis, around the bounding box's centre
        lo, hi = m.bounds
        centre = (lo + hi) / 2
        r = float(np.linalg.norm(m.vertices[:, :2] - centre[:2], axis=1).max())
        h = float(hi[2] - lo[2])
        sid = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=h, collisionFramePosition=centre.tolist(),
                                      physicsClientId=cid)
        solid = trimesh.creation.cylinder(radius=r, height=h, sections=64, transform=pose_matrix(centre))
    elif b.collision == "mesh":
        sid = pb.createCollisionShape(
            pb.GEOM_MESH,
            vertices=m.vertices.tolist(),
            indices=m.faces.reshape(-1).astype(int).tolist(),
            flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
            physicsClientId=cid,
        )
        solid = None
    elif b.collision == "convex_decomposition":
        sid = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(convex_decomposition(m)), physicsClientId=cid)
        solid = _solid(m)
    else:  # convex hull: hand Bullet the hull's vertices only (fewer points, same hull)
        solid = m.convex_hull
        sid = pb.createCollisionShape(pb.GEOM_MESH, vertices=solid.vertices.tolist(), physicsClientId=cid)
    if sid < 0:
        raise PhysicsError(f"Bullet could not build a {b.collision!r} collision shape")
    return sid, solid


VHACD_RESOLUTION = 100_000


def convex_decomposition(mesh: trimesh.Trimesh, resolution: int = VHACD_RESOLUTION) -> Path:
    """An .obj of convex parts approximating ``mesh`` (V-HACD via pybullet), cached by content.

    Bullet loads a multi-object .obj as a compound of convex hulls. V-HACD takes about a second
    per mesh, so results are kept in the on-disk cache (``$WORLDGEN_CACHE/vhacd``).
    """
    data = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False)
    key = content_key("vhacd-v1", str(resolution), data)
    folder = cache_dir("vhacd") or Path(tempfile.gettempdir()) / f"worldgen-vhacd-{os.getuid()}"
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{key}.obj"
    if out.is_file():
        return out
    with tempfile.TemporaryDirectory() as tmp:
        src, dst, log = Path(tmp) / "in.obj", Path(tmp) / "out.obj", Path(tmp) / "log.txt"
        src.write_text(data)
        # V-HACD prints its progress on the C-level stdout: run it in a child so ours stays clean
        code = (f"import pybullet as p; c = p.connect(p.DIRECT); "
                f"p.vhacd({str(src)!r}, {str(dst)!r}, {str(log)!r}, resolution={int(resolution)}, physicsClientId=c)")
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=600)
        if proc.returncode != 0 or not dst.is_file() or dst.stat().st_size == 0:
            raise PhysicsError(f"V-HACD convex decomposition failed: {proc.stderr.decode(errors='replace')[-200:]}")
        write_atomic(out, dst.read_bytes())
        if not out.is_file():  # cache not writable: keep a private copy for this process
            out = Path(tempfile.mkdtemp()) / f"{key}.obj"
            out.write_bytes(dst.read_bytes())
    return out


def _inertia(solid: trimesh.Trimesh, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments and axes (rotation, det +1) of ``solid`` about the body origin."""
    I = solid.moment_inertia_frame(np.eye(4)) * (mass / solid.mass)  # trimesh's default density is 1
    off = np.abs(I - np.diag(np.diag(I))).max()
    if off <= 1e-9 * np.trace(I):  # already principal: keep the frame exactly the mesh frame
        return np.diag(I).copy(), np.eye(3)
    moments, axes = np.linalg.eigh(I)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return moments, axes


def _add_body(b: RigidBody, T: np.ndarray, cid: int) -> tuple[int, np.ndarray, np.ndarray | None]:
    """Create ``b`` in Bullet; returns (body id, inverse of its inertial frame in the mesh frame, moments)."""
    try:
        sid, solid = _shape(b, cid)
    except pb.error as exc:
        raise PhysicsError(f"Bullet rejected a {b.collision!r} collision shape: {exc}") from None
    axes = np.eye(3)
    moments = None
    if b.dynamic:
        moments, axes = _inertia(solid, float(b.mass))
    inertial = pose_matrix(np.zeros(3), Rotation.from_matrix(axes))
    uid = pb.createMultiBody(
        baseMass=float(b.mass) if b.dynamic else 0.0,
        baseCollisionShapeIndex=sid,
        basePosition=T[:3, 3].tolist(),
        baseOrientation=Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
        baseInertialFramePosition=[0.0, 0.0, 0.0],
        baseInertialFrameOrientation=Rotation.from_matrix(axes).as_quat().tolist(),
        physicsClientId=cid,
    )
    dyn = dict(lateralFriction=float(b.friction), restitution=float(b.restitution),
               rollingFriction=float(b.rolling_friction))
    if b.collision_margin is not None:
        dyn["collisionMargin"] = float(b.collision_margin)
    if b.dynamic:
        dyn.update(
            localInertiaDiagonal=moments.tolist(),
            linearDamping=float(b.linear_damping),
            angularDamping=float(b.angular_damping),
        )
        if b.ccd:
            r = float(np.linalg.norm(b.mesh.vertices, axis=1).max())
            dyn.update(ccdSweptSphereRadius=0.5 * r, contactProcessingThreshold=0.0)
    pb.changeDynamics(uid, -1, physicsClientId=cid, **dyn)
    if b.dynamic:
        pb.resetBaseVelocity(
            uid, list(map(float, b.linear_velocity)), list(map(float, b.angular_velocity)), physicsClientId=cid
        )
    return uid, invert(inertial), moments
