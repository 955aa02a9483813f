"""Fragmentation generator: the break happens at the impact, pieces move as one before it, momentum holds."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.spatial import ConvexHull

from worldgen.generators import class_names, generate_scene
from worldgen.physics import HULL_MARGIN
from worldgen.spec import load_spec
from worldgen.transforms import invert
from worldgen.writer import frame_metadata

from conftest import SPECS

FPS = 60.0
SPEED = 15.0
MASS = 0.008
DENSITY = 2300.0  # the shipped spec's
SHOT = ["generator.fragmentation.physics.gravity=0", f"generator.fragmentation.projectile.speed={SPEED}",
        "generator.fragmentation.targets=['library:can:1']", "generator.fragmentation.projectile.aim=[0,0,0]",
        "generator.fragmentation.projectile.start=[-0.6,0,0.06]", "dataset.frames=8", "camera.resolution=[32,24]"]


@pytest.fixture(scope="module")
def shot():
    spec = load_spec(SPECS / "fragmentation.toml", SHOT)
    return spec, generate_scene(spec, 0)


def _parts(scene):
    frags = [o for o in scene.objects if o.parent is not None]
    (proj,) = [o for o in scene.objects if o.name == "projectile"]
    return frags, proj


def test_break_happens_at_the_impact_frame(shot):
    spec, scene = shot
    frags, proj = _parts(scene)
    assert len(frags) >= 10
    assert {o.parent for o in frags} == {"can"} and "can" not in [o.name for o in scene.objects]
    assert {scene.class_names[o.semantic_class] for o in frags} == {"fragment of can"}
    # closed form: first time the projectile's sphere touches the target's convex hull (Bullet collides hulls,
    # with their margin), the projectile moving in a straight line (no gravity) at the spec's speed
    hull = ConvexHull(np.concatenate([o.mesh.vertices @ o.poses[0][:3, :3].T + o.poses[0][:3, 3] for o in frags]))
    radius = float(np.abs(proj.mesh.vertices).max())
    start = proj.poses[0][:3, 3]
    velocity = (proj.poses[1][:3, 3] - start) * FPS
    assert abs(np.linalg.norm(velocity) - SPEED) < 1e-6
    def gap(t):  # distance from the sphere's centre to the hull (exact where the nearest feature is a facet)
        return float(((start + t * velocity) @ hull.equations[:, :3].T + hull.equations[:, 3]).max())

    coarse = np.linspace(0.0, 0.1, 1001)
    t_near = coarse[np.argmin([gap(t) for t in coarse])]
    t_contact = brentq(lambda t: gap(t) - radius - HULL_MARGIN, 0.0, t_near, xtol=1e-9)
    assert 0.1 < (t_contact * FPS) % 1.0 < 0.9  # the frame is unambiguous (Bullet reports contact a step later)
    impact_frame = math.ceil(t_contact * FPS)
    assert all(o.detached_from == impact_frame for o in frags)
    # before: the pieces move as one rigid body; after: they come apart
    ref = frags[0]
    for o in frags[1:]:
        rel = [invert(ref.poses[k]) @ o.poses[k] for k in range(scene.frames)]
        for k in range(1, impact_frame):
            np.testing.assert_allclose(rel[k], rel[0], atol=1e-9)
    moved = max(np.abs(invert(ref.poses[-1]) @ o.poses[-1] - invert(ref.poses[0]) @ o.poses[0]).max() for o in frags)
    assert moved > 1e-3
    # the NPZ says so too
    for k in range(scene.frames):
        meta = frame_metadata(scene, 0, k)
        parents = dict(zip(meta["object_names"], meta["object_parents"]))
        detached = dict(zip(meta["object_names"], meta["object_detached"]))
        assert all(parents[o.name] == "can" and detached[o.name] == (k >= impact_frame) for o in frags)
        assert parents["projectile"] == "" and not detached["projectile"]


def test_momentum_is_conserved_through_the_break(shot):
    spec, scene = shot
    frags, proj = _parts(scene)
    before = MASS * SPEED  # along +x; nothing else moves and there is no gravity
    for k in (scene.frames - 3, scene.frames - 2):  # well after the break
        p = MASS * (proj.poses[k + 1][:3, 3] - proj.poses[k][:3, 3]) * FPS
        for o in frags:  # mass from density x the piece's own volume: an independent mass model
            p = p + DENSITY * o.mesh.volume * (o.poses[k + 1][:3, 3] - o.poses[k][:3, 3]) * FPS
        assert abs(p[0] - before) <= 0.05 * before
        assert abs(p[1]) <= 0.05 * before and abs(p[2]) <= 0.05 * before
    # the pieces nearest the impact side took the impulse: they move fastest
    speed = {o.name: np.linalg.norm(o.poses[-1][:3, 3] - o.poses[-2][:3, 3]) * FPS for o in frags}
    hit_side = sorted(frags, key=lambda o: o.poses[0][0, 3])  # smallest x faces the projectile
    assert max(speed[o.name] for o in hit_side[:4]) > 2 * np.median(list(speed.values()))


def test_deterministic(shot):
    spec, scene = shot
    again = generate_scene(spec, 0)
    assert [o.name for o in again.objects] == [o.name for o in scene.objects]
    for a, b in zip(scene.objects, again.objects):
        assert a.poses.tobytes() == b.poses.tobytes()
        assert a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
        assert a.instance_id == b.instance_id and a.semantic_class == b.semantic_class


FIELD = """
[dataset]
name = "field-break"
seed = 3
scenes = 1
frames = 6
fps = 20

[generator]
kind = "fragmentation"

[generator.fragmentation]
targets = ["library:block:1"]
size = 0.1

[generator.fragmentation.fracture]
pieces = 6
seeds = "uniform"
trigger = "field"
threshold = {threshold}

[generator.fragmentation.physics]
gravity = 0.0
timestep = 0.001
density = 1000.0

[[generator.fragmentation.physics.fields]]
type = "attractor"
centre = [5.0, 0.0, 0.05]
strength = 2.0                  # m/s^2, constant falloff
keys = [[0.0, 0.0], [1.0, 1.0]] # ramps up linearly over the first second

[camera]
resolution = [16, 12]
motion = "static"
"""


def test_field_above_threshold_breaks_the_object(tmp_path):
    threshold = 0.05  # N
    path = tmp_path / "field.toml"
    path.write_text(textwrap.dedent(FIELD.format(threshold=threshold)))
    spec = load_spec(path)
    assert "projectile" not in class_names(spec)
    scene = generate_scene(spec, 0)
    frags = [o for o in scene.objects if o.parent is not None]
    assert len(frags) >= 6
    mass = DENSITY / 2.3 * sum(o.mesh.volume for o in frags)  # density 1000
    # the attractor's force on the target is m * 2 m/s^2 * t: it passes the threshold at t* = thr / (2 m)
    t_break = threshold / (2.0 * mass)
    assert 0.1 < (t_break * 20) % 1.0 < 0.9
    assert all(o.detached_from == math.ceil(t_break * 20) for o in frags)
