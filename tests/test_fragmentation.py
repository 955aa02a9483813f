"""Fragmentation generator: the break happens at the impact, pieces move as one before it, momentum holds."""

from __future__ import annotations

import dataclasses
import math
import textwrap

import numpy as np
import pytest
from conftest import SPECS
from scipy.optimize import brentq
from scipy.spatial import ConvexHull

from worldgen.generators import class_names, generate_scene
from worldgen.physics import HULL_MARGIN
from worldgen.spec import load_spec
from worldgen.transforms import invert
from worldgen.writer import frame_metadata

FPS = 60.0
SPEED = 15.0
MASS = 0.008
DENSITY = 2300.0  # the shipped spec's
SHOT = [
    "generator.fragmentation.physics.gravity=0",
    f"generator.fragmentation.projectile.speed={SPEED}",
    "generator.fragmentation.targets=['library:can:1']",
    "generator.fragmentation.projectile.aim=[0,0,0]",
    "generator.fragmentation.projectile.start=[-0.6,0,0.06]",
    "dataset.frames=8",
    "camera.resolution=[32,24]",
]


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
    assert {o.parent for o in frags} == {"can"}
    (can,) = [o for o in scene.objects if o.name == "can"]
    assert scene.class_names[can.semantic_class] == "can" and can.parent is None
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
    frames = np.arange(scene.frames)
    assert np.array_equal(can.visible, frames < impact_frame)
    assert all(np.array_equal(o.visible, frames >= impact_frame) for o in frags)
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
        visible = dict(zip(meta["object_names"], meta["object_visible"]))
        assert all(parents[o.name] == "can" for o in frags)
        assert all(visible[o.name] == (k >= impact_frame) for o in frags)
        assert visible["can"] == (k < impact_frame) and parents["can"] == ""
        assert parents["projectile"] == "" and visible["projectile"]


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


# ------------------------------------------------------------------ rendering across the break

ALL_GT = {"instance", "depth", "flow_fw", "flow_bw"}


@pytest.fixture(scope="module")
def rendered():
    """The shot at 128x96, rendered by the exact path; plus the same scene with the fragments shown in every
    frame (the former model: they tile the can, so it is the reference for depth and flow across the break)."""
    from worldgen.renderers.raycast import RaycastRenderer

    spec = load_spec(SPECS / "fragmentation.toml", [*SHOT, "camera.resolution=[128,96]"])
    scene = generate_scene(spec, 0)
    tiled = dataclasses.replace(
        scene, objects=[dataclasses.replace(o, visible=None) for o in scene.objects if o.name != "can"]
    )
    r = RaycastRenderer()
    return scene, r.render(scene, 0, ALL_GT), r.render(tiled, 0, ALL_GT)


def test_one_instance_before_the_break_and_the_fragments_after(rendered):
    scene, out, _ = rendered
    frags, proj = _parts(scene)
    (can,) = [o for o in scene.objects if o.name == "can"]
    (ground,) = [o for o in scene.objects if o.name == "ground"]
    d = frags[0].detached_from
    assert 0 < d < scene.frames - 1
    others = {0, ground.instance_id, proj.instance_id}
    frag_ids = {o.instance_id for o in frags}
    for k, fr in enumerate(out):
        seen = set(np.unique(fr["instance"]).tolist()) - others
        if k < d:
            assert seen == {can.instance_id}, k
        else:
            assert seen and seen <= frag_ids, k
            assert (fr["instance"] == can.instance_id).sum() == 0


def test_depth_and_flow_are_continuous_across_the_break(rendered):
    scene, out, tiled = rendered
    frags, _ = _parts(scene)
    d = frags[0].detached_from
    target = out[d - 1]["instance"] == [o for o in scene.objects if o.name == "can"][0].instance_id
    assert target.sum() > 200
    for k in range(scene.frames):  # the intact can and the union of its fragments have one outer surface
        np.testing.assert_allclose(out[k]["depth"], tiled[k]["depth"], rtol=1e-9)
    # flow into the break frame follows the fragment that holds each surface point of the intact can,
    # and flow back from it lands on the intact can: both as if the fragments had been there all along
    for key, k in (("flow_fw", d - 1), ("flow_bw", d)):
        a, b = out[k], tiled[k]
        agree = a[key + "_valid"] == b[key + "_valid"]
        assert agree.mean() >= 0.995, key
        both = a[key + "_valid"] & b[key + "_valid"]
        np.testing.assert_allclose(a[key][both], b[key][both], atol=1e-4)
    fw = out[d - 1]["flow_fw_valid"][target]
    assert fw.mean() > 0.9  # the can's surface is seen again on the fragments
    # freshly exposed inner faces (points off the can's surface, carried back into its rest frame) were
    # inside the can: no backward flow there; points on its surface seen at d - 1 do have it
    (can,) = [o for o in scene.objects if o.name == "can"]
    fr, cam = out[d], scene.cameras[0]
    ii, jj = np.nonzero(np.isin(fr["instance"], [o.instance_id for o in frags]))
    z = fr["depth"][ii, jj].astype(np.float64)
    rays = np.stack([jj + 0.5, ii + 0.5, np.ones_like(z)], axis=1) @ np.linalg.inv(cam.intrinsics(d)).T
    world = (rays * z[:, None]) @ cam.poses[d][:3, :3].T + cam.poses[d][:3, 3]
    by_id = {o.instance_id: o for o in frags}
    local = np.empty_like(world)
    for n, (i, j) in enumerate(zip(ii, jj)):
        o = by_id[int(fr["instance"][i, j])]
        M = invert(can.poses[d - 1]) @ o.poses[d - 1] @ invert(o.poses[d])
        local[n] = M[:3, :3] @ world[n] + M[:3, 3]
    hull = ConvexHull(can.mesh.vertices)  # the can is convex: distance inside = -(max plane offset)
    assert abs(hull.volume - can.mesh.volume) < 1e-9
    dist = -(local @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)
    inner = dist > 1e-4  # depth is float32: ~1e-7 relative
    assert inner.sum() >= 5 and (~inner).sum() >= 50
    assert not fr["flow_bw_valid"][ii[inner], jj[inner]].any()
    assert fr["flow_bw_valid"][ii[~inner], jj[~inner]].mean() > 0.8
