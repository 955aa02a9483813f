"""Voronoi fracture: closed pieces that tile the parent exactly (checked against independent computations)."""

from __future__ import annotations

import manifold3d
import numpy as np
import pytest
import trimesh

from worldgen.asset_library import make
from worldgen.fracture import FractureError, fracture, inside_points, to_manifold


def _check_partition(parent: trimesh.Trimesh, pieces, seeds):
    assert pieces
    for p in pieces:
        assert p.mesh.is_watertight and p.mesh.is_winding_consistent and p.mesh.volume > 0
    # volumes: trimesh's divergence-theorem volume of every piece vs the parent's (not manifold3d's numbers)
    total = sum(p.mesh.volume for p in pieces)
    assert abs(total - parent.volume) <= 1e-3 * parent.volume
    assert abs(total - parent.volume) <= 1e-9 * parent.volume  # in fact exact to rounding
    # no overlap: every pairwise intersection has (numerically) no volume
    solids = [to_manifold(p.mesh) for p in pieces]
    for i in range(len(solids)):
        for j in range(i + 1, len(solids)):
            assert (solids[i] ^ solids[j]).volume() <= 1e-9 * parent.volume
    # the Voronoi property, from its definition: a piece's points are nearest to its own seed
    for p in pieces:
        d = np.linalg.norm(p.mesh.vertices[:, None, :] - seeds[None], axis=2)
        own = d[:, p.cell]
        assert np.all(own <= d.min(axis=1) + 1e-9)


def test_sphere_uniform_seeds_partition_exactly():
    parent = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    seeds = inside_points(parent, 12, np.random.default_rng(1))
    assert np.all(np.linalg.norm(seeds, axis=1) < 0.5)  # inside: closed form for a sphere (|p| < r)
    pieces = fracture(parent, seeds)
    assert len(pieces) == 12  # a convex solid: every cell is one convex piece
    _check_partition(parent, pieces, seeds)


def test_concave_mug_impact_seeds_give_connected_pieces():
    mug, _ = make("mug", 0)
    impact = np.array([mug.bounds[1][0], 0.0, 0.5 * mug.bounds[1][2]])  # on the outer wall, opposite the handle
    rng = np.random.default_rng(3)
    seeds = inside_points(mug, 16, rng, "impact", impact, spread=0.25)
    pieces = fracture(mug, seeds)
    assert len(pieces) >= 16  # cells that cut the mug in two give two pieces
    _check_partition(mug, pieces, seeds)
    for p in pieces:
        assert len(p.mesh.split(only_watertight=False)) == 1  # each piece is one rigid body
    # clustered seeds make small pieces near the impact and large ones far from it
    near = [p.volume for p in pieces if np.linalg.norm(p.mesh.center_mass - impact) < 0.3]
    far = [p.volume for p in pieces if np.linalg.norm(p.mesh.center_mass - impact) > 0.6]
    assert near and far and np.median(near) < np.median(far)


def test_uniform_seeds_fill_the_solid():
    box = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    seeds = inside_points(box, 4000, np.random.default_rng(0))
    assert np.all(np.abs(seeds) < [1.0, 0.5, 0.5])
    np.testing.assert_allclose(seeds.mean(axis=0), 0.0, atol=0.03)
    np.testing.assert_allclose(seeds.std(axis=0), np.array([2.0, 1.0, 1.0]) / np.sqrt(12), rtol=0.05)


def test_deterministic():
    mesh, _ = make("rock", 2)
    a = fracture(mesh, inside_points(mesh, 8, np.random.default_rng(5)))
    b = fracture(mesh, inside_points(mesh, 8, np.random.default_rng(5)))
    assert len(a) == len(b)
    for p, q in zip(a, b):
        assert p.cell == q.cell
        assert p.mesh.vertices.tobytes() == q.mesh.vertices.tobytes()
        assert p.mesh.faces.tobytes() == q.mesh.faces.tobytes()


def test_open_mesh_and_bad_seeds_are_refused():
    tray = trimesh.creation.box().slice_plane([0, 0, 0.4], [0, 0, -1])  # no lid
    with pytest.raises(FractureError, match="tray: not a closed solid"):
        fracture(tray, np.zeros((1, 3)), name="tray")
    cube = trimesh.creation.box()
    with pytest.raises(FractureError, match="distinct"):
        fracture(cube, np.zeros((2, 3)))
    with pytest.raises(FractureError, match="unknown seed mode"):
        inside_points(cube, 3, np.random.default_rng(0), "radial")
    with pytest.raises(FractureError, match="needs an impact point"):
        inside_points(cube, 3, np.random.default_rng(0), "impact")


def test_single_seed_is_the_whole_solid():
    cube = trimesh.creation.box()
    (piece,) = fracture(cube, np.array([[0.1, 0.0, 0.0]]))
    assert abs(piece.volume - 1.0) < 1e-12
    assert isinstance(to_manifold(piece.mesh), manifold3d.Manifold)
