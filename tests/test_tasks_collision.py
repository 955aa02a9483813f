"""The collision query: exact distances to cylinders, boxes and meshes (walls with holes, thrown bodies)."""

from __future__ import annotations

import numpy as np
import trimesh
from conftest import SPECS

from worldgen.collision import BoxShape, CollisionWorld, CylinderShape, MeshShape
from worldgen.generators import generate_scene
from worldgen.spec import load_spec


def cylinder_distance(p, base, r, h):
    """Independent closed form by regions: beside the side, over a cap, off the rim circle, or inside."""
    rho = np.hypot(p[0] - base[0], p[1] - base[1])
    z0, z1 = base[2], base[2] + h
    if z0 <= p[2] <= z1:
        return rho - r if rho >= r else -min(r - rho, p[2] - z0, z1 - p[2])
    dz = z0 - p[2] if p[2] < z0 else p[2] - z1
    return dz if rho <= r else float(np.hypot(rho - r, dz))


def test_forest_cylinders_match_the_analytic_distance():
    scene = generate_scene(load_spec(SPECS / "forest.toml", ["dataset.frames=1", "camera.resolution=[32,24]"]), 0)
    task = scene.task
    world = CollisionWorld.from_scene(scene, 0, exclude=(task.ground_id,))
    rng = np.random.default_rng(0)
    pts = np.concatenate(
        [
            rng.uniform([-1, -3, -0.5], [8, 3, 2.5], (400, 3)),
            # points right next to, on and inside the surfaces
            *[np.array(o.position) + rng.normal(0, 0.3, (20, 3)) + [0, 0, 0.9] for o in task.obstacles],
        ]
    )
    got, ids = world.nearest(pts, 0.1)
    for p, d, i in zip(pts, got, ids):
        ref = min(cylinder_distance(p, o.position, o.radius, o.height) for o in task.obstacles) - 0.1
        assert abs(d - ref) < 1e-6
        o = next(o for o in task.obstacles if o.instance_id == i)
        assert abs(cylinder_distance(p, o.position, o.radius, o.height) - 0.1 - d) < 1e-6  # the named obstacle


def test_boxes_match_their_exact_mesh_distance():
    scene = generate_scene(
        load_spec(
            SPECS / "forest.toml",
            ['generator.forest.obstacles="boxes"', "dataset.frames=1", "camera.resolution=[32,24]"],
        ),
        0,
    )
    task = scene.task
    analytic = CollisionWorld.from_scene(scene, 0, exclude=(task.ground_id,))
    assert all(isinstance(s, BoxShape) for s in analytic.shapes)
    rng = np.random.default_rng(1)
    pts = np.concatenate(
        [
            rng.uniform([-1, -3, -0.2], [8, 3, 1.5], (300, 3)),
            *[np.array(o.position) + rng.normal(0, 0.2, (10, 3)) + [0, 0, 0.1] for o in task.obstacles],
        ]
    )
    for o in task.obstacles:  # each box alone: analytic signed distance vs trimesh's exact triangle distance
        obj = scene.objects[o.instance_id - 1]
        mesh = obj.mesh.copy()
        mesh.apply_transform(obj.poses[0])
        ref = MeshShape(o.instance_id, mesh).signed_distance(pts)
        box = next(s for s in analytic.shapes if s.instance_id == o.instance_id)
        assert np.max(np.abs(box.signed_distance(pts) - ref)) < 1e-6


def test_primitives_by_hand():
    cyl = CylinderShape(1, np.array([0.0, 0.0, 0.0]), 0.24, 1.83)
    p = np.array([[1.0, 0.0, 1.0], [0.0, 0.0, 2.83], [0.24 + 0.3, 0.0, 1.83 + 0.4], [0.0, 0.1, 1.0]])
    assert np.allclose(cyl.signed_distance(p), [0.76, 1.0, 0.5, -0.14], atol=1e-12)
    box = BoxShape(2, np.eye(4), np.array([0.6, 0.6, 0.6]))
    assert np.allclose(
        box.signed_distance(np.array([[1.3, 0, 0], [0.0, 0.0, 0.0], [0.6, 0.7, 0.3]])), [1.0, -0.3, 0.5], atol=1e-12
    )
    world = CollisionWorld([cyl, box])
    assert abs(world.distance(np.array([2.0, 0.0, 0.5]), robot_radius=0.2) - (np.hypot(1.7, 0.2) - 0.2)) < 1e-12  # box


def test_gap_wall_distance_at_a_hole_centre_is_its_clearance():
    """The wall mesh with holes, queried exactly: from a hole's inscribed-circle centre the nearest surface is
    the rim, at the circle's radius (the hole's side walls are perpendicular to the face)."""
    spec = load_spec(SPECS / "gap.toml", ["dataset.frames=1", "camera.resolution=[32,24]"])
    scene = generate_scene(spec, 0)
    wall = CollisionWorld.from_scene(scene, 0, exclude=(1, 3))  # the foreground wall alone
    for hole in scene.task.holes:
        d = wall.distance(hole.centre + [0.0, 0.01, 0.0])  # 1 cm into the 2 cm slab, in the hole
        assert abs(d - hole.radius) < 1e-5
        assert wall.distance(hole.centre, robot_radius=hole.radius + 0.01) < 0  # a wider robot touches the rim
    t = scene.task  # 0.5 m in front of the face near a corner (holes keep to the middle half of the wall)
    hw, hh = t.wall_half_size
    probe = t.wall_origin + (hw - 0.6) * t.wall_axes[0] + (hh - 0.6) * t.wall_axes[1] + 0.5 * t.wall_normal
    assert abs(wall.distance(probe) - 0.5) < 1e-9


def test_thrown_objects_move_with_their_frame():
    spec = load_spec(SPECS / "dodge.toml", ["dataset.frames=20", "camera.resolution=[32,24]"])
    scene = generate_scene(spec, 0)
    throw = scene.task.throws[0]
    obj = next(o for o in scene.objects if o.instance_id == throw.instance_id)
    others = tuple(o.instance_id for o in scene.objects if o is not obj)
    probe = scene.task.hover_position
    dists = []
    for f in (0, 19):
        world = CollisionWorld.from_scene(scene, f, exclude=others)
        posed = trimesh.Trimesh(obj.mesh.vertices @ obj.poses[f][:3, :3].T + obj.poses[f][:3, 3], obj.mesh.faces)
        ref = trimesh.proximity.closest_point(posed, [probe])[1][0]
        dists.append(world.distance(probe))
        assert abs(dists[-1] - ref) < 1e-9
    assert dists[1] < dists[0] - 1.0  # it came closer: the query follows the frame's pose


def test_nearest_is_the_minimum_over_every_shape():
    """The nearest-sphere-first search with its bounds gives exactly what evaluating every shape at every point
    gives: the smallest signed distance, ties to the earlier shape (thrown bodies, walls and the ground: meshes)."""
    spec = load_spec(SPECS / "dodge.toml", ["dataset.frames=2", "camera.resolution=[32,24]"])
    world = CollisionWorld.from_scene(generate_scene(spec, 0), 1)
    assert sum(isinstance(s, MeshShape) for s in world.shapes) >= 3
    rng = np.random.default_rng(2)
    lo, hi = np.min([s.mesh.bounds[0] for s in world.shapes], 0), np.max([s.mesh.bounds[1] for s in world.shapes], 0)
    pts = rng.uniform(lo - 1, hi + 1, (500, 3))
    every = np.stack([s.signed_distance(pts) for s in world.shapes])  # (shapes, points)
    first = every.argmin(axis=0)  # argmin: the first of equal minima
    d, ids = world.nearest(pts, 0.05)
    np.testing.assert_array_equal(d, every.min(axis=0) - 0.05)
    np.testing.assert_array_equal(ids, [world.shapes[k].instance_id for k in first])
    one, one_id = world.nearest(pts[7])
    assert one[0] == every[:, 7].min() and one_id[0] == ids[7]
