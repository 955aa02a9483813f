"""What a simulation takes and gives: rigid bodies, kinematic paths, pushes, settings, results.

Plain data; :func:`check_body` is the one place a body is validated (the world and the runner both call it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

COLLISION_SHAPES = ("convex_hull", "convex_decomposition", "mesh", "box", "sphere", "cylinder")
HULL_MARGIN = 0.001  # metres: Bullet's default margin around convex-hull (and decomposed) shapes, outside the mesh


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


def check_body(i: int, b: RigidBody) -> np.ndarray:
    T = np.asarray(b.pose, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise PhysicsError(f"body {i}: pose must be a finite 4x4 matrix")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise PhysicsError(f"body {i}: pose must be rigid (rotation + translation, no scale)")
    if b.collision not in COLLISION_SHAPES:
        raise PhysicsError(
            f"body {i}: unknown collision {b.collision!r} (expected one of: {', '.join(COLLISION_SHAPES)})"
        )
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
