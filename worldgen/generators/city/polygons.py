"""OSM areas as shapely polygons in the local frame, and flat meshes made from polygons.

A closed way is a polygon; a multipolygon relation's outer member ways are joined into rings
with ``shapely.ops.polygonize`` and its inner rings are cut out. Invalid rings (self-touching,
bow-ties, wrong orientation) are repaired with ``shapely.make_valid``; whatever is still not a
polygon of at least ``MIN_AREA`` is dropped, and every outcome is counted in an
:class:`AreaCounts`, so nothing is lost silently. Ways that reference nodes missing from the
file (features cut by the extract's boundary) cannot be closed and are counted as incomplete.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
import trimesh
from shapely import affinity
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.ops import polygonize, unary_union

from .osm import OsmData, Relation, Way
from .projection import LocalFrame

MIN_AREA = 0.5  # m^2; smaller repaired remnants are dropped as invalid


@dataclass
class AreaCounts:
    """What happened to the candidate areas of one kind (e.g. building footprints)."""

    candidates: int = 0
    built: int = 0
    repaired: int = 0  # invalid as mapped, kept after make_valid
    incomplete: int = 0  # references nodes or member ways that are not in the file
    invalid: int = 0  # nothing polygonal of MIN_AREA survives the repair
    outside: int = 0  # outside the crop or the camera's view
    dropped_ids: list = field(default_factory=list)  # ("w"/"r", id, reason) of incomplete/invalid ones

    def dropped(self) -> int:
        return self.incomplete + self.invalid

    def summary(self, what: str) -> str:
        return (
            f"{what}: {self.built} built of {self.candidates} ({self.repaired} repaired); dropped "
            f"{self.incomplete} incomplete (nodes outside the file), {self.invalid} invalid; "
            f"{self.outside} outside the crop/view"
        )


def polygonal(geom) -> Polygon | MultiPolygon | None:
    """The polygonal part of a geometry (make_valid may return collections with lines), or None."""
    if geom is None or geom.is_empty:
        return None
    if isinstance(geom, (Polygon, MultiPolygon)):
        return geom
    parts = [g for g in getattr(geom, "geoms", []) if isinstance(g, (Polygon, MultiPolygon))]
    if not parts:
        return None
    merged = unary_union(parts)
    return merged if isinstance(merged, (Polygon, MultiPolygon)) and not merged.is_empty else None


def _repair(poly) -> tuple[Polygon | MultiPolygon | None, str]:
    if poly.is_valid and poly.area >= MIN_AREA:
        return poly, "ok"
    fixed = polygonal(shapely.make_valid(poly)) if not poly.is_valid else poly
    if fixed is None or fixed.area < MIN_AREA:
        return None, "invalid"
    return fixed, "repaired"


def way_polygon(way: Way, frame: LocalFrame):
    """(polygon or None, status) of a closed way; status is ok / repaired / incomplete / invalid / open."""
    if not way.closed:
        return None, "open"
    if not way.complete:
        return None, "incomplete"
    return _repair(Polygon(frame.forward(way.lonlat)))


def relation_polygon(rel: Relation, ways: dict, frame: LocalFrame):
    """(polygon or None, status) of a multipolygon relation: outer rings minus inner rings."""
    rings = {"outer": [], "inner": []}
    for kind, ref, role in rel.members:
        if kind != "w":
            continue
        way = ways.get(ref)
        if way is None or not way.complete:
            return None, "incomplete"
        role = "inner" if role == "inner" else "outer"  # untagged roles are outer, as osmium assumes
        if len(way.refs) >= 2:
            rings[role].append(LineString(frame.forward(way.lonlat)))
    if not rings["outer"]:
        return None, "incomplete"
    outer = unary_union(list(polygonize(unary_union(rings["outer"]))))
    if outer.is_empty:
        return None, "incomplete"  # outer ways do not close into a ring
    inner = unary_union(list(polygonize(unary_union(rings["inner"])))) if rings["inner"] else None
    poly = outer.difference(inner) if inner is not None and not inner.is_empty else outer
    poly = polygonal(poly)
    if poly is None:
        return None, "invalid"
    return _repair(poly)


def collect_areas(osm: OsmData, frame: LocalFrame, select, counts: AreaCounts) -> list[tuple[str, int, dict, object]]:
    """[(type "w"/"r", osm id, tags, polygon)] of every way and relation whose tags ``select`` accepts."""
    out = []
    for way in osm.ways.values():
        if not select(way.tags) or not way.closed:
            continue
        counts.candidates += 1
        poly, status = way_polygon(way, frame)
        _count(counts, status, "w", way.id)
        if poly is not None:
            out.append(("w", way.id, way.tags, poly))
    for rel in osm.relations:
        if not select(rel.tags):
            continue
        counts.candidates += 1
        poly, status = relation_polygon(rel, osm.ways, frame)
        _count(counts, status, "r", rel.id)
        if poly is not None:
            out.append(("r", rel.id, rel.tags, poly))
    return out


def _count(counts: AreaCounts, status: str, kind: str, osm_id: int) -> None:
    if status == "repaired":
        counts.repaired += 1
    elif status in ("incomplete", "invalid"):
        setattr(counts, status, getattr(counts, status) + 1)
        counts.dropped_ids.append((kind, osm_id, status))


def parts(geom) -> list[Polygon]:
    """The polygons of a Polygon / MultiPolygon / collection (empty list for empty or non-areal)."""
    geom = polygonal(geom)
    if geom is None:
        return []
    return [geom] if isinstance(geom, Polygon) else [g for g in geom.geoms if not g.is_empty]


def flat_mesh(geom, z: float, origin=(0.0, 0.0)) -> trimesh.Trimesh:
    """The triangulated top face of a (multi)polygon at height z, vertices relative to ``origin``."""
    verts, faces, n = [], [], 0
    for poly in parts(geom):
        v, f = trimesh.creation.triangulate_polygon(poly)
        if len(f) == 0:
            continue
        verts.append(np.column_stack([v - np.asarray(origin), np.full(len(v), z)]))
        faces.append(f + n)
        n += len(v)
    if not verts:
        return trimesh.Trimesh()
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)


def slab_mesh(geom, z0: float, z1: float, origin=(0.0, 0.0)) -> trimesh.Trimesh:
    """A prism of the (multi)polygon from z0 to z1 (walls, bottom and top), vertices relative to ``origin``."""
    meshes = []
    for poly in parts(geom):
        shifted = affinity.translate(poly, -origin[0], -origin[1])
        m = trimesh.creation.extrude_polygon(shifted, z1 - z0)
        m.apply_translation((0.0, 0.0, z0))
        meshes.append(m)
    return concat(meshes)


def concat(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    meshes = [m for m in meshes if len(m.faces)]
    if not meshes:
        return trimesh.Trimesh()
    if len(meshes) == 1:
        return meshes[0]
    return trimesh.util.concatenate(meshes)
