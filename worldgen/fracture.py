"""Voronoi fracture: break a closed mesh into the pieces of a Voronoi partition of seed points.

Each fragment is the solid intersected with one Voronoi cell. A cell is built as a convex
polytope by trimming a box with the bisector planes of its seed and every other seed, and the
intersection is done by manifold3d (the boolean kernel trimesh uses) in float64: the result is
watertight by construction. Neighbouring cells are trimmed by bit-identical planes (the
bisector of (i, j) is the exact negation of that of (j, i)), so fragments neither overlap nor
leave gaps and their volumes sum to the parent's.

Seeds come from an explicit ``numpy.random.Generator``: the same generator gives the same cut.
"""

from __future__ import annotations

from dataclasses import dataclass

import manifold3d
import numpy as np
import trimesh

SEED_MODES = ("uniform", "impact")


class FractureError(ValueError):
    """The mesh cannot be fractured (not a closed solid) or the seed request is impossible."""


@dataclass
class Fragment:
    mesh: trimesh.Trimesh  # in the parent's frame (not re-centred)
    cell: int  # index of the seed whose Voronoi cell this piece lies in
    volume: float  # m^3


_MANIFOLD_ERROR = getattr(manifold3d, "ManifoldError", ())  # () catches nothing: manifold3d 3.x has no such class


def to_manifold(mesh: trimesh.Trimesh, name: str = "mesh") -> manifold3d.Manifold:
    """The mesh as a float64 manifold3d solid; a mesh that is not a closed, oriented 2-manifold is refused."""
    geo = mesh.copy()
    geo.merge_vertices(merge_tex=True, merge_norm=True)  # UV/normal seams would open the surface
    try:
        solid = manifold3d.Manifold(
            manifold3d.Mesh64(
                vert_properties=np.ascontiguousarray(geo.vertices, dtype=np.float64),
                tri_verts=np.ascontiguousarray(geo.faces, dtype=np.uint64),
            )
        )
    except _MANIFOLD_ERROR as e:  # manifold3d 4 raises where 3.x returned a solid with an error status
        raise FractureError(f"{name}: not a closed solid ({e}); only watertight meshes can be fractured") from None
    if solid.status() != manifold3d.Error.NoError or solid.is_empty():
        raise FractureError(
            f"{name}: not a closed solid ({solid.status().name}); only watertight meshes can be fractured"
        )
    if solid.volume() <= 0:
        raise FractureError(f"{name}: mesh encloses no volume (inside-out or flat)")
    return solid


def from_manifold(solid: manifold3d.Manifold) -> trimesh.Trimesh:
    m = solid.to_mesh64()
    return trimesh.Trimesh(
        np.asarray(m.vert_properties, dtype=np.float64)[:, :3], np.asarray(m.tri_verts, dtype=np.int64), process=False
    )


def inside_points(
    mesh: trimesh.Trimesh,
    n: int,
    rng: np.random.Generator,
    mode: str = "uniform",
    impact: np.ndarray | None = None,
    spread: float = 0.25,
    max_rounds: int = 200,
) -> np.ndarray:
    """``n`` seed points strictly inside ``mesh``.

    ``uniform``: uniform in the solid (rejection from its bounding box). ``impact``: Gaussian
    around ``impact`` with sigma ``spread`` x the mesh's longest extent, kept where inside, so
    fragments are small near the impact and large far from it.
    """
    if mode not in SEED_MODES:
        raise FractureError(f"unknown seed mode {mode!r} (expected one of: {', '.join(SEED_MODES)})")
    if n < 1:
        raise FractureError(f"need at least one seed, got {n}")
    if mode == "impact" and impact is None:
        raise FractureError("seed mode 'impact' needs an impact point")
    to_manifold(mesh)  # refuse open meshes: "inside" means nothing for them
    lo, hi = mesh.bounds
    size = float((hi - lo).max())
    found: list[np.ndarray] = []
    have = 0
    batch = max(64, 8 * n)
    for _ in range(max_rounds):
        if mode == "uniform":
            pts = rng.uniform(lo, hi, size=(batch, 3))
        else:
            pts = np.asarray(impact, dtype=np.float64) + rng.normal(0.0, spread * size, size=(batch, 3))
        keep = pts[_contains(mesh, pts)]
        found.append(keep)
        have += len(keep)
        if have >= n:
            return np.concatenate(found)[:n]
    raise FractureError(f"found only {have} of {n} seed points inside the mesh (is it very thin?)")


def _contains(mesh: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    """Inside test by ray parity (trimesh), restricted to the bounding box."""
    lo, hi = mesh.bounds
    inbox = np.all((pts > lo) & (pts < hi), axis=1)
    out = np.zeros(len(pts), dtype=bool)
    if inbox.any():
        out[inbox] = mesh.contains(pts[inbox])
    return out


def voronoi_cells(seeds: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[manifold3d.Manifold]:
    """Convex Voronoi cells of ``seeds`` clipped to the box [lo, hi]: the box trimmed by bisector planes."""
    seeds = np.asarray(seeds, dtype=np.float64)
    if len(np.unique(seeds, axis=0)) != len(seeds):
        raise FractureError("seed points must be distinct")
    box = manifold3d.Manifold.cube(tuple(map(float, hi - lo))).translate(tuple(map(float, lo)))
    cells = []
    for i, s in enumerate(seeds):
        cell = box
        # nearest first: the early planes cut the most, so later trims work on a small polytope
        for j in np.argsort(np.linalg.norm(seeds - s, axis=1), kind="stable"):
            if j == i:
                continue
            # keep {x : (x - m) . (s_i - s_j) >= 0}; for (j, i) this plane is the exact negation
            normal = s - seeds[j]
            mid = (s + seeds[j]) * 0.5
            cell = cell.trim_by_plane(
                tuple(map(float, normal / np.linalg.norm(normal))), float(np.dot(normal / np.linalg.norm(normal), mid))
            )
            if cell.is_empty():
                break
        cells.append(cell)
    return cells


def fracture(
    mesh: trimesh.Trimesh, seeds: np.ndarray, split_disconnected: bool = True, name: str = "mesh"
) -> list[Fragment]:
    """The pieces of ``mesh`` cut by the Voronoi cells of ``seeds`` (same frame as ``mesh``).

    A cell that cuts the solid into disconnected parts (e.g. a cup's handle and the wall beside
    it) gives one fragment per part when ``split_disconnected``: each piece is then one rigid body.
    Pieces with no volume (a cell grazing the surface) are dropped.
    """
    seeds = np.asarray(seeds, dtype=np.float64).reshape(-1, 3)
    if len(seeds) == 0:
        raise FractureError("need at least one seed point")
    solid = to_manifold(mesh, name)
    lo, hi = mesh.bounds
    pad = 0.01 * float((hi - lo).max()) + 1e-9
    lo_box, hi_box = np.minimum(lo, seeds.min(axis=0)) - pad, np.maximum(hi, seeds.max(axis=0)) + pad
    tiny = 1e-12 * solid.volume()
    out = []
    for i, cell in enumerate(voronoi_cells(seeds, lo_box, hi_box)):
        piece = solid ^ cell
        if piece.is_empty():
            continue
        for part in piece.decompose() if split_disconnected else [piece]:
            vol = part.volume()
            if vol > tiny:
                out.append(Fragment(from_manifold(part), i, float(vol)))
    return out
