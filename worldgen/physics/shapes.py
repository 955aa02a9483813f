"""Bullet collision shapes of a rigid body, and the inertia of the solid each shape stands for."""

from __future__ import annotations

import ctypes
import sys
from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..transforms import invert, pose_matrix
from .bullet import pb
from .model import PhysicsError, RigidBody
from .vhacd import convex_decomposition

_DECREF = ctypes.pythonapi.Py_DecRef
_DECREF.argtypes = [ctypes.py_object]
_DECREF.restype = None


def create_collision_shape(cid: int, geometry: int, **kwargs: Any) -> int:
    """``pb.createCollisionShape`` that does not keep the lists it is given.

    pybullet 3.2.7 takes two new references to each list argument and to each vertex list in it and never
    releases them (``sys.getrefcount``), so every collision mesh a process ever built stayed in memory:
    tracemalloc counted 232 kB per pile scene over 30, 2.3 GB over 10,000 scenes on one worker. The lists here are
    the call's own, fresh from ``tolist()`` (no other code or thread holds them or their numbers, bar CPython's
    shared small ints, which are never freed and are left alone), so the references the call adds to them and
    to their numbers are counted and released after it: none with a pybullet that does not leak.
    """
    objects = [o for v in kwargs.values() if isinstance(v, list) for o in _owned(v)]
    before = [sys.getrefcount(o) for o in objects]
    sid = pb.createCollisionShape(geometry, physicsClientId=cid, **kwargs)
    after = [sys.getrefcount(o) for o in objects]  # counted as before was: a zip's tuple would hold one more
    for o, n, m in zip(objects, before, after):
        for _ in range(m - n):
            _DECREF(o)
    return sid


def _owned(values: list) -> list:
    """``values``, its nested lists and their numbers, but for CPython's cached small ints (-5 to 256)."""
    out: list = [values]
    for v in values:
        if isinstance(v, list):
            out.extend(_owned(v))
        elif isinstance(v, float) or (isinstance(v, int) and not -5 <= v <= 256):
            out.append(v)
    return out


def _solid(m: trimesh.Trimesh) -> trimesh.Trimesh:
    """The solid whose inertia a body gets: the mesh when it is closed, else its convex hull."""
    return m if m.is_watertight and m.volume > 0 else m.convex_hull


def _shape(b: RigidBody, cid: int) -> tuple[int, trimesh.Trimesh | None]:
    """Bullet collision shape, plus a mesh of the same solid for the inertia tensor."""
    m = b.mesh
    if b.collision == "box":
        lo, hi = m.bounds
        centre, half = (lo + hi) / 2, (hi - lo) / 2
        sid = create_collision_shape(
            cid, pb.GEOM_BOX, halfExtents=half.tolist(), collisionFramePosition=centre.tolist()
        )
        solid = trimesh.creation.box(extents=hi - lo, transform=pose_matrix(centre))
    elif b.collision == "sphere":
        r = float(np.linalg.norm(m.vertices, axis=1).max())
        sid = create_collision_shape(cid, pb.GEOM_SPHERE, radius=r)
        solid = trimesh.creation.icosphere(subdivisions=3, radius=r)
    elif b.collision == "cylinder":  # along the local z axis, around the bounding box's centre
        lo, hi = m.bounds
        centre = (lo + hi) / 2
        r = float(np.linalg.norm(m.vertices[:, :2] - centre[:2], axis=1).max())
        h = float(hi[2] - lo[2])
        sid = create_collision_shape(cid, pb.GEOM_CYLINDER, radius=r, height=h, collisionFramePosition=centre.tolist())
        solid = trimesh.creation.cylinder(radius=r, height=h, sections=64, transform=pose_matrix(centre))
    elif b.collision == "mesh":
        sid = create_collision_shape(
            cid,
            pb.GEOM_MESH,
            vertices=m.vertices.tolist(),
            indices=m.faces.reshape(-1).astype(int).tolist(),
            flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
        )
        solid = None
    elif b.collision == "convex_decomposition":
        sid = create_collision_shape(cid, pb.GEOM_MESH, fileName=str(convex_decomposition(m)))
        solid = _solid(m)
    else:  # convex hull: hand Bullet the hull's vertices only (fewer points, same hull)
        solid = m.convex_hull
        sid = create_collision_shape(cid, pb.GEOM_MESH, vertices=solid.vertices.tolist())
    if sid < 0:
        raise PhysicsError(f"Bullet could not build a {b.collision!r} collision shape")
    return sid, solid


def _inertia(solid: trimesh.Trimesh, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments and axes (rotation, det +1) of ``solid`` about the body origin."""
    inertia = solid.moment_inertia_frame(np.eye(4)) * (mass / solid.mass)  # trimesh's default density is 1
    off = np.abs(inertia - np.diag(np.diag(inertia))).max()
    if off <= 1e-9 * np.trace(inertia):  # already principal: keep the frame exactly the mesh frame
        return np.diag(inertia).copy(), np.eye(3)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return moments, axes


def add_body(b: RigidBody, T: np.ndarray, cid: int) -> tuple[int, np.ndarray, np.ndarray | None]:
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
    dyn = dict(
        lateralFriction=float(b.friction), restitution=float(b.restitution), rollingFriction=float(b.rolling_friction)
    )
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
