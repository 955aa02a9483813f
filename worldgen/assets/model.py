"""An asset (a normalised mesh with its class, colour, texture and shading) and the checks every source applies."""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh


class AssetError(ValueError):
    """A bad asset source; the one-line message names the file (and line, for list files)."""


@dataclass
class Asset:
    name: str  # e.g. "cube", "ant", "mug" (file stem for files)
    category: str  # semantic class name
    mesh: trimesh.Trimesh  # normalised: centred at its centre of mass, longest extent 1 m
    base_color: tuple[float, float, float] | None  # .mtl diffuse (Kd), if any
    texture: str | None  # absolute path of the .mtl map_Kd image, if any
    smooth: bool  # shade with interpolated normals (curved primitives, scanned meshes)
    collision_ok: bool = True  # closed 2-manifold: exact-mesh / decomposed collision allowed

    def copy(self) -> Asset:
        return dataclasses.replace(self, mesh=self.mesh.copy())


@dataclass
class AssetRef:
    """An asset known by name and class before it is loaded (dataset sources hold thousands)."""

    name: str
    category: str
    loader: Callable[[], Asset]

    def load(self) -> Asset:
        return self.loader()


def normalise(mesh: trimesh.Trimesh, size: float, name: str = "mesh") -> trimesh.Trimesh:
    """Copy of ``mesh`` (metres) centred at its centre of mass, longest AABB extent == ``size``.

    Non-watertight meshes have no defined volume, so their convex hull's centre of mass is used
    (collision uses the hull anyway) and a warning is emitted.
    """
    if not (np.isfinite(size) and size > 0):
        raise AssetError(f"{name}: size must be a positive number, got {size!r}")
    out = mesh.copy()
    if len(out.faces) == 0 or len(out.vertices) == 0:
        raise AssetError(f"{name}: mesh has no faces")
    if not np.isfinite(out.vertices).all():
        raise AssetError(f"{name}: mesh has non-finite vertices")
    extent = float(out.extents.max())
    if not extent > 0 or not out.area > 1e-12 * extent**2:
        raise AssetError(f"{name}: degenerate mesh (zero area)")
    geo = out.copy()  # UV/normal seams split vertices; merge them so watertightness is geometric
    geo.merge_vertices(merge_tex=True, merge_norm=True)
    if geo.is_watertight and abs(geo.volume) > 1e-12 * extent**3:
        com = geo.center_mass
    else:
        if not geo.is_watertight:
            warnings.warn(f"{name}: mesh is not watertight; using its convex hull's centre of mass", stacklevel=2)
        try:
            hull = geo.convex_hull
        except Exception as exc:  # qhull fails on flat/collinear input
            raise AssetError(f"{name}: degenerate mesh (zero volume): {one_line(exc)}") from None
        if not abs(hull.volume) > 1e-12 * extent**3:
            raise AssetError(f"{name}: degenerate mesh (zero volume)")
        com = hull.center_mass
    out.apply_translation(-np.asarray(com))
    out.apply_scale(size / extent)
    return out


def validate(mesh: trimesh.Trimesh, name: str = "mesh") -> bool:
    """True for a closed 2-manifold without degenerate faces; otherwise warn that collision uses the convex hull."""
    geo = mesh.copy()
    geo.merge_vertices(merge_tex=True, merge_norm=True)
    _, counts = np.unique(geo.edges_sorted, axis=0, return_counts=True)
    open_edges, nonmanifold = int((counts == 1).sum()), int((counts > 2).sum())
    degenerate = int((geo.area_faces <= 1e-14 * float(geo.extents.max()) ** 2).sum())
    problems = [
        f"{n} {what}"
        for n, what in (
            (open_edges, "open edges"),
            (nonmanifold, "non-manifold edges"),
            (degenerate, "degenerate faces"),
        )
        if n
    ]
    if problems:
        warnings.warn(
            f"{name}: not a closed 2-manifold ({', '.join(problems)}); "
            f"its collision shape falls back to the convex hull",
            stacklevel=2,
        )
    return not problems


def one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())
