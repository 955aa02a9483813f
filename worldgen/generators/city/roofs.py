"""Roof meshes over a footprint: flat, gabled, hipped and pyramidal.

Pitched roofs are built in the footprint's minimum rotated rectangle (long axis u, short axis v,
half-lengths a >= b unless ``roof:orientation=across`` swaps them). The rectangle is split into
the planar facets of the ideal roof over it (gabled: two halves meeting at the ridge; hipped:
the rectangle's straight skeleton, two trapezoids and two triangles of equal pitch; pyramidal:
four triangles meeting at the centre). Each facet is intersected with the footprint, triangulated
and lifted onto its plane; wherever the roof surface along the footprint's outline is above the
eaves (gable ends, and the outline of non-rectangular footprints), a vertical wall closes the gap.

For rectangular footprints this is the exact roof. For other shapes it is the rectangle's roof
clipped to the footprint (no straight skeleton of the footprint itself): the top view still covers
the footprint exactly, but an L-shaped house gets one ridge rather than two. Holes (courtyards)
are respected: facets are clipped by the footprint, holes included.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from shapely.geometry import Point, Polygon

from .polygons import parts, slab_mesh

FLAT_ROOF_THICKNESS = 0.3  # m: a flat roof is a slab on top of the walls (its own semantic class)


def rectangle_frame(poly) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """(centre, u, v, a, b) of the minimum rotated rectangle: unit long axis u, short axis v, half-lengths."""
    rect = poly.minimum_rotated_rectangle
    c = np.asarray(rect.exterior.coords)[:4]
    e0, e1 = c[1] - c[0], c[2] - c[1]
    l0, l1 = np.linalg.norm(e0), np.linalg.norm(e1)
    if l0 >= l1:
        u, a, b = e0 / max(l0, 1e-12), l0 / 2, l1 / 2
    else:
        u, a, b = e1 / max(l1, 1e-12), l1 / 2, l0 / 2
    v = np.array([-u[1], u[0]])
    return c.mean(axis=0), u, v, a, b


def pitched_height(poly, pitch_deg: float, across: bool = False) -> float:
    """Ridge height above the eaves of a pitched roof of ``pitch_deg`` over this footprint."""
    _, _, _, a, b = rectangle_frame(poly)
    half = a if across else b
    return math.tan(math.radians(pitch_deg)) * half


def _facets(shape: str, a: float, b: float) -> list[tuple[list, tuple[float, float, float]]]:
    """[(polygon in (s, t), (alpha, beta, gamma))]: facet height / ridge height = alpha + beta s + gamma t."""
    if shape == "gabled":
        return [
            ([(-a, 0), (a, 0), (a, b), (-a, b)], (1.0, 0.0, -1 / b)),
            ([(-a, -b), (a, -b), (a, 0), (-a, 0)], (1.0, 0.0, 1 / b)),
        ]
    if shape == "hipped":
        d = a - b
        return [
            ([(-a, b), (-d, 0), (d, 0), (a, b)], (1.0, 0.0, -1 / b)),
            ([(-a, -b), (a, -b), (d, 0), (-d, 0)], (1.0, 0.0, 1 / b)),
            ([(a, -b), (a, b), (d, 0)], (a / b, -1 / b, 0.0)),
            ([(-a, b), (-a, -b), (-d, 0)], (a / b, 1 / b, 0.0)),
        ]
    if shape == "pyramidal":
        return [
            ([(-a, b), (0, 0), (a, b)], (1.0, 0.0, -1 / b)),
            ([(-a, -b), (a, -b), (0, 0)], (1.0, 0.0, 1 / b)),
            ([(a, -b), (a, b), (0, 0)], (1.0, -1 / a, 0.0)),
            ([(-a, b), (-a, -b), (0, 0)], (1.0, 1 / a, 0.0)),
        ]
    raise ValueError(f"unknown roof shape {shape!r}")


def roof_mesh(poly, eaves: float, shape: str, ridge: float, across: bool = False, origin=(0.0, 0.0)) -> trimesh.Trimesh:
    """The roof over ``poly`` (local frame) with its eaves at height ``eaves`` and ridge ``ridge`` above them.

    Flat roofs are a slab of FLAT_ROOF_THICKNESS ending at ``eaves`` (the building's top); vertices
    are relative to ``origin``.
    """
    if shape == "flat" or ridge <= 1e-6:
        return slab_mesh(poly, eaves - FLAT_ROOF_THICKNESS, eaves, origin)
    centre, u, v, a, b = rectangle_frame(poly)
    if across:
        u, v, a, b = v, -u, b, a
    if b <= 1e-6 or a <= 1e-6:
        return slab_mesh(poly, eaves - FLAT_ROOF_THICKNESS, eaves, origin)
    a_, b_ = a * (1 + 1e-9) + 1e-6, b * (1 + 1e-9) + 1e-6  # facets cover the rectangle with a hair to spare
    boundary = poly.boundary
    verts, faces, n = [], [], 0

    def lift(xy: np.ndarray, coef) -> np.ndarray:
        s, t = (xy - centre) @ u, (xy - centre) @ v
        z = ridge * np.clip(coef[0] + coef[1] * s + coef[2] * t, 0.0, 1.0)
        return eaves + z

    for st, coef in _facets(shape, a_, b_):
        st = np.asarray(st, dtype=np.float64)
        facet = Polygon(centre + st[:, :1] * u + st[:, 1:] * v)
        for piece in parts(poly.intersection(facet)):
            v2, f2 = trimesh.creation.triangulate_polygon(piece)
            if len(f2):
                verts.append(np.column_stack([v2, lift(v2, coef)]))
                faces.append(f2 + n)
                n += len(v2)
            for ring in [piece.exterior, *piece.interiors]:  # walls up to the roof along the outline
                pts = np.asarray(ring.coords)
                for p, q in zip(pts[:-1], pts[1:]):
                    if np.linalg.norm(q - p) < 1e-9 or boundary.distance(Point((p + q) / 2)) > 1e-6:
                        continue
                    zp, zq = lift(np.array([p, q]), coef)
                    if max(zp, zq) - eaves < 1e-6:
                        continue
                    verts.append(np.array([[*p, eaves], [*q, eaves], [*q, zq], [*p, zp]]))
                    faces.append(np.array([[0, 1, 2], [0, 2, 3]]) + n)
                    n += 4
    base_v, base_f = [], []
    for piece in parts(poly):  # underside at the eaves closes the solid
        v2, f2 = trimesh.creation.triangulate_polygon(piece)
        base_v.append(np.column_stack([v2, np.full(len(v2), eaves)]))
        base_f.append(f2[:, ::-1] + n)
        n += len(v2)
    vertices = np.concatenate(verts + base_v)
    vertices[:, :2] -= np.asarray(origin)
    return trimesh.Trimesh(vertices, np.concatenate(faces + base_f), process=False)
