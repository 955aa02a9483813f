"""Deterministic rigid-body simulation with Bullet (pybullet, headless DIRECT).

Each call owns a private physics client (always disconnected), so calls are independent within
one process and across worker processes, and the same input gives bit-identical poses.
Frames are sampled on whole simulation steps, so recorded times are exact.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from .transforms import invert, pose_matrix

COLLISION_SHAPES = ("convex_hull", "mesh", "box", "sphere")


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
class RigidBody:
    """A rigid mesh. Bullet multiplies the two bodies' restitutions (and frictions) in a contact."""

    mesh: trimesh.Trimesh  # local frame; for dynamic bodies centred at its centre of mass
    pose: np.ndarray  # (4, 4) initial local-to-world
    dynamic: bool = True
    mass: float = 1.0  # kg (ignored for static)
    friction: float = 0.5
    restitution: float = 0.2
    collision: str = "convex_hull"  # "convex_hull" | "mesh" (static only) | "box" | "sphere"
    linear_velocity: tuple = (0.0, 0.0, 0.0)  # m/s, world frame
    angular_velocity: tuple = (0.0, 0.0, 0.0)  # rad/s, world frame
    linear_damping: float = 0.0  # Bullet's default 0.04 would spoil free fall
    angular_damping: float = 0.04  # Bullet's default
    rolling_friction: float = 0.0  # Bullet's default; > 0 (e.g. 1e-3) stops spheres rolling forever


@dataclass
class PhysicsSettings:
    gravity: tuple = (0.0, 0.0, -9.81)
    timestep: float = 1 / 240
    substeps: int = 1
    warmup: float = 0.0  # seconds simulated before the first recorded frame


class PhysicsError(ValueError):
    """Invalid simulation input."""


def simulate(bodies: list[RigidBody], settings: PhysicsSettings, frames: int, fps: float) -> np.ndarray:
    """(len(bodies), frames, 4, 4) local-to-world poses at t = warmup + k/fps."""
    if frames < 0 or not fps > 0:
        raise PhysicsError(f"need frames >= 0 and fps > 0, got frames={frames}, fps={fps}")
    if not settings.timestep > 0 or int(settings.substeps) < 1:
        raise PhysicsError(f"need timestep > 0 and substeps >= 1, got {settings.timestep}, {settings.substeps}")
    per_frame = _whole_steps(1.0 / fps, settings.timestep, "the frame interval 1/fps")
    warmup = _whole_steps(settings.warmup, settings.timestep, "warmup") if settings.warmup else 0
    if per_frame < 1:
        raise PhysicsError("timestep must not exceed the frame interval 1/fps")
    poses = [_check_body(i, b) for i, b in enumerate(bodies)]
    out = np.empty((len(bodies), frames, 4, 4))
    out[:] = np.stack(poses)[:, None] if bodies else 0.0  # static bodies (and t = 0) keep the exact input
    cid = pb.connect(pb.DIRECT)
    if cid < 0:
        raise PhysicsError("could not start a pybullet DIRECT client")
    try:
        pb.setPhysicsEngineParameter(
            fixedTimeStep=settings.timestep,
            numSubSteps=int(settings.substeps),
            deterministicOverlappingPairs=1,
            physicsClientId=cid,
        )
        pb.setGravity(*map(float, settings.gravity), physicsClientId=cid)
        handles = [_add_body(b, T, cid) for b, T in zip(bodies, poses)]
        step = 0
        for k in range(frames):
            target = warmup + k * per_frame
            while step < target:
                pb.stepSimulation(physicsClientId=cid)
                step += 1
            if step == 0:
                continue
            for i, (uid, inertial_inv) in enumerate(handles):
                if bodies[i].dynamic:
                    pos, quat = pb.getBasePositionAndOrientation(uid, physicsClientId=cid)
                    # Bullet reports the inertial frame; map back to the mesh frame
                    out[i, k] = pose_matrix(pos, Rotation.from_quat(quat)) @ inertial_inv
    finally:
        pb.disconnect(physicsClientId=cid)
    return out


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
    if len(b.mesh.faces) == 0:
        raise PhysicsError(f"body {i}: empty mesh")
    return T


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
    elif b.collision == "mesh":
        sid = pb.createCollisionShape(
            pb.GEOM_MESH,
            vertices=m.vertices.tolist(),
            indices=m.faces.reshape(-1).astype(int).tolist(),
            flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
            physicsClientId=cid,
        )
        solid = None
    else:  # convex hull: hand Bullet the hull's vertices only (fewer points, same hull)
        solid = m.convex_hull
        sid = pb.createCollisionShape(pb.GEOM_MESH, vertices=solid.vertices.tolist(), physicsClientId=cid)
    if sid < 0:
        raise PhysicsError(f"Bullet could not build a {b.collision!r} collision shape")
    return sid, solid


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


def _add_body(b: RigidBody, T: np.ndarray, cid: int) -> tuple[int, np.ndarray]:
    """Create ``b`` in Bullet; returns (body id, inverse of its inertial frame in the mesh frame)."""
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
    if b.dynamic:
        dyn.update(
            localInertiaDiagonal=moments.tolist(),
            linearDamping=float(b.linear_damping),
            angularDamping=float(b.angular_damping),
        )
    pb.changeDynamics(uid, -1, physicsClientId=cid, **dyn)
    if b.dynamic:
        pb.resetBaseVelocity(
            uid, list(map(float, b.linear_velocity)), list(map(float, b.angular_velocity)), physicsClientId=cid
        )
    return uid, invert(inertial)
