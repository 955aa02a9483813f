"""The flagship pile spec shows a settled pile; the falling variant lands within its frames; count may be 0."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from worldgen.generators import generate_scene
from worldgen.spec import SpecError, load_spec

SPECS = Path(__file__).resolve().parents[1] / "scenespecs"
CONTACT = 0.01  # m


def _surface(obj, frame: int, n: int = 400) -> np.ndarray:
    """Points on the object's surface (and its vertices) in world coordinates at ``frame``."""
    pts, _ = trimesh.sample.sample_surface_even(obj.mesh, n, seed=0)
    pts = np.concatenate([pts, obj.mesh.vertices])
    return pts @ obj.poses[frame][:3, :3].T + obj.poses[frame][:3, 3]


def contact_gaps(scene, frame: int, reach: float = 0.12) -> dict[str, float]:
    """Each dynamic object's distance (m) to the nearest other body at ``frame``.

    From points sampled on the object to the exact triangles of every other body (within
    ``reach``; farther reads as ``reach``): a resting contact reads ~0, an object in flight its clearance.
    """
    world = {}
    for o in scene.objects:
        m = o.mesh.copy()
        m.apply_transform(o.poses[frame])
        world[o.name] = m
    gaps = {}
    for o in scene.objects:
        if not o.dynamic:
            continue
        pts, best = _surface(o, frame), reach
        for name, m in world.items():
            lo, hi = m.bounds
            near = pts[np.all((pts > lo - reach) & (pts < hi + reach), axis=1)]
            if name == o.name or not len(near):
                continue
            _, d, _ = trimesh.proximity.closest_point_naive(m, near)
            best = min(best, float(d.min()))
        gaps[o.name] = best
    return gaps


def test_flagship_pile_is_at_rest_on_its_last_frame():
    spec = load_spec(SPECS / "pile.toml", ["camera.resolution=[32,24]"])
    for index in range(2):
        scene = generate_scene(spec, index)
        gaps = contact_gaps(scene, scene.frames - 1)
        assert max(gaps.values()) < CONTACT, (index, gaps)
        for o in scene.objects:  # resting: nothing moves over the recording
            assert np.abs(o.poses[-1, :3, 3] - o.poses[0, :3, 3]).max() < 1e-3, (index, o.name)


def test_falling_variant_starts_in_the_air_and_lands():
    spec = load_spec(SPECS / "pile_falling.toml", ["camera.resolution=[32,24]"])
    scene = generate_scene(spec, 0)
    first, last = contact_gaps(scene, 0), contact_gaps(scene, scene.frames - 1)
    assert max(first.values()) > 0.1  # mid-air at frame 0
    assert max(last.values()) < CONTACT, last


def test_count_zero_builds_a_scene_of_explicit_objects_only():
    spec = load_spec(SPECS / "pile.toml", ["generator.pile.count=0", "dataset.frames=2"])
    scene = generate_scene(spec, 0)
    assert [o.name for o in scene.objects] == ["ground", "crate"]
    with pytest.raises(SpecError, match=r"generator\.pile\.count"):
        load_spec(SPECS / "pile.toml", ["generator.pile.count=-1"])
