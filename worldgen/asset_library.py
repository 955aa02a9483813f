"""The offline asset library: procedural, seeded families of closed meshes with semantic classes.

``library:FAMILY`` gives ``DEFAULT_VARIANTS`` variants of a family, ``library:FAMILY:N`` gives
N; variant *k* of a family is the same mesh on every machine (its own random stream, seeded by
the family name and *k*). Every mesh is a closed, oriented solid (built with manifold3d
booleans and revolutions, or by displacing a closed sphere), so it can be fractured, gets exact
inertia and is normalised like any other asset (centred, 1 m longest side).

Families (semantic class = family name):
rocks (noise-displaced icospheres), moss and grass clumps, household objects in the spirit of
YCB (mug and bowl by revolution, cup, bottle, can, box) and toy blocks.
"""

from __future__ import annotations

import colorsys
import math
import zlib

import manifold3d
import numpy as np
import trimesh

DEFAULT_VARIANTS = 4
MAX_VARIANTS = 1000
_SEGMENTS = 48  # around revolved shapes


def _m2t(m: manifold3d.Manifold) -> trimesh.Trimesh:
    mesh = m.to_mesh64()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts, dtype=np.int64))


def _t2m(t: trimesh.Trimesh) -> manifold3d.Manifold:
    return manifold3d.Manifold(
        manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(t.vertices, dtype=np.float64),
            tri_verts=np.ascontiguousarray(t.faces, dtype=np.uint64),
        )
    )


def _revolve(profile: list[tuple[float, float]]) -> manifold3d.Manifold:
    """Solid of revolution about z of a closed (r, z) polygon given counter-clockwise."""
    return manifold3d.Manifold.revolve(manifold3d.CrossSection([np.asarray(profile, dtype=np.float64)]), _SEGMENTS)


def _hsv(h, s, v) -> tuple[float, float, float]:
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h % 1.0, s, v))


# -- families ---------------------------------------------------------------------------------


def rock(rng: np.random.Generator):
    """An icosphere displaced along its normals by smooth random noise, squashed into an ellipsoid."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    v = sphere.vertices
    r = np.ones(len(v))
    for octave in range(4):
        freq = 1.5 * 2**octave
        k = rng.normal(size=(6, 3)) * freq
        phase = rng.uniform(0, 2 * np.pi, size=6)
        amp = 0.22 / 2**octave / np.sqrt(6)
        r += amp * np.sin(v @ k.T + phase).sum(axis=1)
    scale = rng.uniform([0.8, 0.6, 0.45], [1.0, 0.9, 0.7])
    mesh = trimesh.Trimesh(v * r[:, None] * scale, sphere.faces)
    grey = rng.uniform(0.3, 0.55)
    return mesh, _hsv(rng.uniform(0.05, 0.12), rng.uniform(0.05, 0.25), grey)


def moss(rng: np.random.Generator):
    """A low cushion: the union of flattened blobs on a thin base."""
    blobs = [manifold3d.Manifold.cylinder(0.08, 0.9, 0.85, _SEGMENTS)]
    for _ in range(int(rng.integers(6, 11))):
        r = rng.uniform(0.25, 0.45)
        c = np.append(rng.uniform(-0.5, 0.5, size=2), 0.05)
        blobs.append(manifold3d.Manifold.sphere(1.0, 24).scale((r, r, r * rng.uniform(0.35, 0.6))).translate(tuple(c)))
    solid = manifold3d.Manifold.batch_boolean(blobs, manifold3d.OpType.Add).trim_by_plane((0, 0, 1), 0.0)
    return _m2t(solid), _hsv(rng.uniform(0.22, 0.32), rng.uniform(0.5, 0.8), rng.uniform(0.3, 0.55))


def grass(rng: np.random.Generator):
    """A tuft: tapered, leaning blades (thin cones) rising from a small base."""
    parts = [manifold3d.Manifold.cylinder(0.05, 0.25, 0.22, 24)]
    for _ in range(int(rng.integers(10, 18))):
        h = rng.uniform(0.6, 1.0)
        blade = manifold3d.Manifold.cylinder(h, 0.025, 0.0, 6)
        tilt = rng.uniform(5, 30)
        blade = blade.rotate((float(tilt), 0.0, float(rng.uniform(0, 360))))
        parts.append(blade.translate(tuple(np.append(rng.uniform(-0.15, 0.15, size=2), 0.01))))
    solid = manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add).trim_by_plane((0, 0, 1), 0.0)
    return _m2t(solid), _hsv(rng.uniform(0.2, 0.3), rng.uniform(0.55, 0.85), rng.uniform(0.35, 0.65))


def _vessel(rng, radius_bottom, radius_top, height, wall, base):
    """Open-topped container by revolving its wall profile (outer side up, rim, inner side down)."""
    profile = [
        (0.0, 0.0),
        (radius_bottom, 0.0),
        (radius_top, height),
        (radius_top - wall, height),
        (radius_bottom - wall * (radius_bottom / radius_top), base),
        (0.0, base),
    ]
    return _revolve(profile)


def mug(rng: np.random.Generator):
    r, h = rng.uniform(0.35, 0.45), rng.uniform(0.8, 1.1)
    body = _vessel(rng, r, r, h, rng.uniform(0.04, 0.06), 0.06)
    ring = rng.uniform(0.18, 0.25)
    thick = rng.uniform(0.045, 0.06)
    handle = _t2m(trimesh.creation.torus(major_radius=ring, minor_radius=thick, major_sections=48, minor_sections=16))
    handle = handle.rotate((90.0, 0.0, 0.0)).translate((r + ring * 0.55, 0.0, h * 0.5))
    handle = handle - manifold3d.Manifold.cylinder(h, r - 0.01, r - 0.01, _SEGMENTS)  # nothing inside the cup
    return _m2t(body + handle), _hsv(rng.uniform(0, 1), rng.uniform(0.2, 0.8), rng.uniform(0.5, 0.95))


def cup(rng: np.random.Generator):
    """A tapered drinking cup (wider at the top), no handle."""
    rb, h = rng.uniform(0.25, 0.32), rng.uniform(0.8, 1.0)
    return _m2t(_vessel(rng, rb, rb * rng.uniform(1.25, 1.5), h, 0.035, 0.04)), _hsv(
        rng.uniform(0, 1), rng.uniform(0.0, 0.5), rng.uniform(0.7, 0.98)
    )


def bowl(rng: np.random.Generator):
    """A rounded bowl: revolved quarter-ellipse wall with a foot ring."""
    R, H, wall = 1.0, rng.uniform(0.35, 0.5), 0.05
    t = np.linspace(0, np.pi / 2, 16)
    outer = [(0.0, 0.0), (0.3, 0.0)] + [(0.3 + (R - 0.3) * math.sin(a), H * (1 - math.cos(a))) for a in t[1:]]
    inner = [(0.3 + (R - wall - 0.3) * math.sin(a), wall + (H - wall) * (1 - math.cos(a))) for a in t[::-1]]
    profile = outer + inner[:-1] + [(0.0, wall)]
    return _m2t(_revolve(profile)), _hsv(rng.uniform(0, 1), rng.uniform(0.1, 0.7), rng.uniform(0.5, 0.95))


def bottle(rng: np.random.Generator):
    """A closed bottle: body, rounded shoulder, neck and cap (solid, as a rigid body sees it)."""
    r, h = rng.uniform(0.16, 0.22), rng.uniform(0.55, 0.7)
    neck, top = rng.uniform(0.05, 0.07), 1.0
    shoulder = [(neck + (r - neck) * math.cos(a), h + 0.18 * math.sin(a)) for a in np.linspace(0, np.pi / 2, 8)]
    profile = (
        [(0.0, 0.0), (r, 0.0)]
        + shoulder
        + [(neck, top - 0.06), (neck * 1.15, top - 0.06), (neck * 1.15, top), (0.0, top)]
    )
    return _m2t(_revolve(profile)), _hsv(rng.uniform(0.25, 0.6), rng.uniform(0.3, 0.9), rng.uniform(0.3, 0.8))


def can(rng: np.random.Generator):
    """A food/drink can with its rims."""
    r, h = rng.uniform(0.26, 0.4), 1.0
    profile = [(0.0, 0.0), (r * 0.92, 0.0), (r, 0.03), (r, h - 0.03), (r * 0.92, h), (0.0, h)]
    return _m2t(_revolve(profile)), _hsv(rng.uniform(0, 1), rng.uniform(0.5, 0.9), rng.uniform(0.6, 0.95))


def box(rng: np.random.Generator):
    """A packaging box (cereal, crackers, sugar): random proportions."""
    ext = np.sort(rng.uniform([0.2, 0.5, 0.8], [0.4, 0.8, 1.0]))
    return trimesh.creation.box(extents=ext), _hsv(rng.uniform(0, 1), rng.uniform(0.5, 0.9), rng.uniform(0.6, 0.95))


def block(rng: np.random.Generator):
    """A toy block: cube, brick, cylinder, triangular prism or arch, in a bright colour."""
    kind = int(rng.integers(5))
    if kind == 0:
        mesh = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    elif kind == 1:
        mesh = trimesh.creation.box(extents=(1.0, 0.5, 0.35))
    elif kind == 2:
        mesh = trimesh.creation.cylinder(radius=0.4, height=1.0, sections=32)
    elif kind == 3:
        tri = manifold3d.CrossSection([np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]])])
        mesh = _m2t(manifold3d.Manifold.extrude(tri, 0.6))
    else:
        arch = manifold3d.Manifold.cube((1.0, 0.4, 0.6)) - manifold3d.Manifold.cylinder(
            0.4, 0.28, 0.28, _SEGMENTS
        ).rotate((90.0, 0.0, 0.0)).translate((0.5, 0.4, 0.0))
        mesh = _m2t(arch)
    palette = [(0.85, 0.1, 0.1), (0.1, 0.3, 0.85), (0.95, 0.8, 0.1), (0.1, 0.65, 0.2), (0.95, 0.5, 0.05)]
    return mesh, palette[int(rng.integers(len(palette)))]


FAMILIES = {
    "rock": rock,
    "moss": moss,
    "grass": grass,
    "mug": mug,
    "cup": cup,
    "bowl": bowl,
    "bottle": bottle,
    "can": can,
    "box": box,
    "block": block,
}
SMOOTH = {"rock", "moss", "mug", "cup", "bowl", "bottle", "can"}


def variant_rng(family: str, variant: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(entropy=zlib.crc32(family.encode()), spawn_key=(variant,)))


def make(family: str, variant: int) -> tuple[trimesh.Trimesh, tuple[float, float, float]]:
    """(closed mesh, base colour) of variant ``variant`` of ``family``; not yet normalised.

    Built afresh on every call: the normalised asset is what :data:`worldgen.assets.CACHE` keeps.
    """
    mesh, color = FAMILIES[family](variant_rng(family, variant))
    return mesh, color
