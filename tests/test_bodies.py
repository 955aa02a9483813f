"""The physics generators' bodies: the mass rule (density x the depicted solid's volume), one builder for both."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import SPECS

from worldgen.assets import load_source
from worldgen.generators import bodies, generate_scene
from worldgen.generators.bodies import solid_volume
from worldgen.spec import load_spec

DENSITY = 400.0

PILE = """
[dataset]
name = "mass"
seed = 5
scenes = 1
frames = 1
fps = 24

[generator]
kind = "pile"

[generator.pile]
count = 3
assets = ["primitive:torus"]
size = 0.3
drop_height = 0.2
spread = 0.3

[generator.pile.physics]
density = 400.0

[[objects]]
name = "ring"
mesh = "library:mug:1"
dynamic = true
position = [1.0, 0.0, 0.5]

[camera]
resolution = [16, 12]
"""


@pytest.fixture
def simulated(monkeypatch):
    """The RigidBody list every generate() call hands to Bullet, by call."""
    calls = []
    real = bodies.run

    def recording(rigid, *args, **kw):
        calls.append(list(rigid))
        return real(rigid, *args, **kw)

    monkeypatch.setattr(bodies, "run", recording)
    return calls


def test_a_closed_non_convex_body_weighs_its_mesh_volume_not_its_collision_hull(tmp_path, simulated):
    path = tmp_path / "mass.toml"
    path.write_text(textwrap.dedent(PILE))
    scene = generate_scene(load_spec(path), 0)
    (rigid,) = simulated
    names = [o.name for o in scene.objects]
    assert names[:2] == ["ground", "ring"] and len(rigid) == 5
    for body in rigid[1:]:  # the mug ([[objects]]) and the dropped tori: closed, far from convex
        mesh = body.mesh
        assert mesh.is_watertight and body.collision == "convex_hull"
        assert mesh.convex_hull.volume > 1.3 * mesh.volume  # the two rules disagree by far more than rounding
        assert body.mass == pytest.approx(DENSITY * mesh.volume, rel=1e-12)


def test_the_fragmentation_target_and_the_pile_share_the_rule(simulated):
    spec = load_spec(
        SPECS / "fragmentation.toml",
        [
            "dataset.frames=1",
            "generator.fragmentation.physics.density=400.0",
            "generator.fragmentation.targets=['library:mug:1']",
        ],
    )
    scene = generate_scene(spec, 0)
    target = next(b for b, o in zip(simulated[0], scene.objects) if o.name == "mug")
    assert target.mass == pytest.approx(DENSITY * target.mesh.volume, rel=1e-12)
    assert target.mass < 0.8 * DENSITY * target.mesh.convex_hull.volume


def test_an_open_mesh_encloses_no_volume_so_it_weighs_its_hull():
    (plane,) = load_source("pyvista:airplane", Path("/"))
    assert not plane.collision_ok
    assert solid_volume(plane.mesh) == pytest.approx(plane.mesh.convex_hull.volume, rel=1e-12)


def test_closedness_is_judged_on_the_geometry_not_on_seam_split_vertices():
    box = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    split = trimesh.Trimesh(
        box.vertices[box.faces].reshape(-1, 3), np.arange(3 * len(box.faces)).reshape(-1, 3), process=False
    )  # every face its own three vertices, as at UV seams
    assert not split.is_watertight
    ell = trimesh.boolean.union([box, trimesh.creation.box(extents=(1.0, 0.5, 2.0))], engine="manifold")
    assert solid_volume(split) == pytest.approx(1.0, rel=1e-12)
    assert solid_volume(ell) == pytest.approx(ell.volume, rel=1e-12) and ell.volume < 0.9 * ell.convex_hull.volume
