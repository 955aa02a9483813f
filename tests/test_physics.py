"""Bullet simulation: analytic free fall, resting contact, piles, determinism, frame sampling."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from worldgen.assets import load_source, normalise
from worldgen.physics import PhysicsError, PhysicsSettings, RigidBody, simulate
from worldgen.transforms import pose_matrix, transform_points

G = 9.81


def ground(collision="box", restitution=1.0):
    mesh = trimesh.creation.box(extents=(10.0, 10.0, 1.0))
    return RigidBody(mesh, pose_matrix((0, 0, -0.5)), dynamic=False, collision=collision, restitution=restitution)


def ball(z, radius=0.1, **kw):
    mesh = normalise(trimesh.creation.icosphere(subdivisions=3), 2 * radius)
    return RigidBody(mesh, pose_matrix((0, 0, z)), collision="sphere", **kw)


@pytest.mark.parametrize("floor", ["box", "mesh"])
def test_free_fall_then_rest(floor):
    h, r = 2.0, 0.1
    fps, frames = 10.0, 30
    s = PhysicsSettings(timestep=1 / 240, substeps=20)  # internal dt 1/4800: Euler error g*t*dt/2 < 1e-3
    poses = simulate([ground(floor), ball(h, r, restitution=0.0)], s, frames, fps)
    assert poses.shape == (2, frames, 4, 4)
    t = np.arange(frames) / fps
    falling = t < np.sqrt(2 * (h - r) / G)
    np.testing.assert_allclose(poses[1, falling, 2, 3], h - G * t[falling] ** 2 / 2, atol=1e-3)
    assert abs(poses[1, -1, 2, 3] - r) < 3e-3  # at rest on the ground after 2.9 s
    np.testing.assert_array_equal(poses[0], np.broadcast_to(ground().pose, (frames, 4, 4)))  # static: exact


def test_restitution_changes_bounce():
    def rebound(e):
        z = simulate([ground(), ball(1.0, restitution=e)], PhysicsSettings(), 120, 60.0)[1, :, 2, 3]
        first_contact = int(np.argmax(z < 0.105))  # ball radius 0.1
        return z[first_contact:].max()

    dead, bouncy = rebound(0.0), rebound(0.9)
    assert dead < 0.11
    assert bouncy > 0.1 + 0.5 * (0.9 * 0.9) * 0.9  # rebound height ~ e^2 * drop height


def test_velocities_and_inertial_frame():
    ant = load_source("pyvista:ant", Path("."))[0].mesh  # asymmetric: rotated principal axes
    R0 = Rotation.from_euler("xyz", [0.3, -0.5, 1.1])
    still = RigidBody(ant.copy(), pose_matrix((1, 2, 3), R0), collision="convex_hull")
    spin = RigidBody(
        trimesh.creation.box(),
        pose_matrix((0, 0, 0)),
        angular_velocity=(0, 0, 1.0),
        linear_velocity=(0.5, 0, 0),
        angular_damping=0.0,
    )
    poses = simulate([still, spin], PhysicsSettings(gravity=(0, 0, 0)), 5, 4.0)
    np.testing.assert_allclose(poses[0], np.broadcast_to(still.pose, poses[0].shape), atol=1e-9)
    t = 1.0
    np.testing.assert_allclose(poses[1, 4, :3, 3], [0.5 * t, 0, 0], atol=1e-9)
    angle = Rotation.from_matrix(poses[1, 4, :3, :3]).as_rotvec()
    np.testing.assert_allclose(angle, [0, 0, 1.0 * t], atol=1e-6)


PILE = """
import numpy as np, trimesh
from pathlib import Path
from scipy.spatial.transform import Rotation
from worldgen.assets import load_source
from worldgen.physics import PhysicsSettings, RigidBody, simulate
from worldgen.transforms import pose_matrix

def pile():
    names = ["cube", "sphere", "cube", "pyvista:ant", "sphere", "cube", "cylinder", "sphere"]
    rots = Rotation.random(len(names), random_state=7)
    bodies = [RigidBody(trimesh.creation.box(extents=(4, 4, 1)), pose_matrix((0, 0, -0.5)), dynamic=False,
                        collision="box")]
    for x, y in [(0.3, 0), (-0.3, 0), (0, 0.3), (0, -0.3)]:  # walls: a 0.5 m pen, so the bodies must stack
        wall = trimesh.creation.box(extents=(0.1 + 0.5 * (x == 0), 0.1 + 0.5 * (y == 0), 1.0))
        bodies.append(RigidBody(wall, pose_matrix((x, y, 0.5)), dynamic=False, collision="box"))
    for i, name in enumerate(names):
        src = name if ":" in name else "primitive:" + name
        mesh = load_source(src, Path("."))[0].mesh
        mesh.apply_scale(0.2)
        xy = 0.06 * np.array([np.cos(2.4 * i), np.sin(2.4 * i)])
        bodies.append(RigidBody(mesh, pose_matrix((*xy, 0.2 + 0.25 * i), rots[i]), mass=0.5 + 0.1 * i))
    return bodies

def run():
    return simulate(pile(), PhysicsSettings(), 31, 10.0)
"""


def _pile_module():
    ns = {}
    exec(PILE, ns)
    return ns


def _depth_inside(hull, points):
    """Depth of points inside a convex hull (> 0 inside): for a convex body, the distance to the nearest facet
    plane. (trimesh.proximity.signed_distance needs rtree, which is not a dependency.)"""
    eq = ConvexHull(hull.vertices).equations  # n.x + d <= 0 inside, |n| = 1
    return -(points @ eq[:, :3].T + eq[:, 3]).max(axis=1)


def test_pile_settles_without_interpenetration():
    ns = _pile_module()
    bodies = ns["pile"]()
    poses = ns["run"]()
    final, moving = poses[:, -1], poses[:, -2]
    hulls = []
    for b, T, T_prev in zip(bodies[5:], final[5:], moving[5:]):  # skip ground and walls
        world = transform_points(T, b.mesh.vertices)
        assert world[:, 2].min() >= -0.01, "body sank below the ground"
        assert abs(T[2, 3] - T_prev[2, 3]) < 5e-3, "body still moving vertically after 3 s"
        hulls.append(b.mesh.convex_hull.copy().apply_transform(T))
    for i, a in enumerate(hulls):
        for j, b in enumerate(hulls):
            if i == j or np.any(a.bounds[0] > b.bounds[1]) or np.any(b.bounds[0] > a.bounds[1]):
                continue
            depth = _depth_inside(b, a.vertices).max()
            assert depth <= 0.01, f"bodies {i} and {j} interpenetrate by {depth:.4f} m"


def test_deterministic_in_process_and_across_processes(tmp_path):
    ns = _pile_module()
    first, second = ns["run"](), ns["run"]()
    assert first.tobytes() == second.tobytes()
    out = tmp_path / "poses.npy"
    script = PILE + f"\nnp.save({str(out)!r}, run())\n"
    subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, timeout=60)
    assert np.load(out).tobytes() == first.tobytes()


def test_timestep_must_divide_frame_interval_and_warmup():
    bodies = [ground(), ball(1.0)]
    with pytest.raises(PhysicsError, match="must divide"):
        simulate(bodies, PhysicsSettings(timestep=1 / 240), 3, 25.0)
    with pytest.raises(PhysicsError, match="must divide"):
        simulate(bodies, PhysicsSettings(timestep=1 / 240, warmup=0.001), 3, 24.0)


def test_warmup_shifts_time():
    s = PhysicsSettings(timestep=1 / 240, warmup=0.25)
    a = simulate([ball(2.0)], s, 2, 4.0)[0, :, 2, 3]
    b = simulate([ball(2.0)], PhysicsSettings(timestep=1 / 240), 3, 4.0)[0, 1:, 2, 3]
    np.testing.assert_array_equal(a, b)


def test_invalid_bodies():
    with pytest.raises(PhysicsError, match="only for static"):
        simulate([RigidBody(trimesh.creation.box(), np.eye(4), collision="mesh")], PhysicsSettings(), 1, 24.0)
    with pytest.raises(PhysicsError, match="rigid"):
        simulate([RigidBody(trimesh.creation.box(), np.diag([2.0, 2, 2, 1]))], PhysicsSettings(), 1, 24.0)
    with pytest.raises(PhysicsError, match="unknown collision"):
        simulate([RigidBody(trimesh.creation.box(), np.eye(4), collision="capsule")], PhysicsSettings(), 1, 24.0)
