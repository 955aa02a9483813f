"""A private Bullet world (one DIRECT client): bodies added and removed, stepped with fields and kinematic paths."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..forcefields import BodyState, total_force
from ..transforms import invert, pose_matrix
from .bullet import pb
from .model import PhysicsError, PhysicsSettings, RigidBody, check_body
from .shapes import add_body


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
        T = check_body(len(self.bodies), body)
        uid, inertial_inv, moments = add_body(body, T, self.cid)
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
        """Bullet's contact points between bodies i and j after the last step: (pos on i, normal j->i, distance,
        force)."""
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
            state = BodyState(
                pos,
                vel,
                np.array([self.bodies[i].mass for i in free], dtype=np.float64),
                np.array([self._area[i] for i in free]),
            )
            forces = total_force(self.settings.fields, state, t)
            for n, i in enumerate(free):
                if forces[n].any():
                    pb.applyExternalForce(
                        self.uids[i], -1, forces[n].tolist(), pos[n].tolist(), pb.WORLD_FRAME, physicsClientId=self.cid
                    )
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
            pb.resetBasePositionAndOrientation(
                self.uids[i],
                W[:3, 3].tolist(),
                Rotation.from_matrix(W[:3, :3]).as_quat().tolist(),
                physicsClientId=self.cid,
            )

    def settled(self, speed: float, angular_speed: float) -> bool:
        for i, u in enumerate(self.uids):
            b = self.bodies[i]
            if u is None or not b.dynamic or b.path is not None:
                continue
            v, w = self.velocity(i)
            if np.linalg.norm(v) > speed or np.linalg.norm(w) > angular_speed:
                return False
        return True
