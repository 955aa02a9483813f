"""Ground areas: water, parks and grass, forests, land use, each a flat polygon with its material.

Areas are closed ways and multipolygon relations (assembled and repaired as in polygons.py)
whose tags match AREA_RULES. They are drawn as flat surfaces a few millimetres above the ground
plane, in LAYER order so a pond in a park shows. The open sea is not drawn: OSM maps it only by
``natural=coastline`` ways, which a crop cuts into open lines (the ground covers it).
Forests and parks get trees at the spec's densities (Poisson count, uniform positions), never in
buildings, on roads or in water.

Areas of one layer often overlap (a lawn mapped inside a park): drawn at the same height, their
coincident faces make Cycles' rays start on one and hit the other at distance ~0, so every
light path is blocked and the overlap renders black. :func:`drawn_surfaces` therefore cuts each
area's surface where a smaller area of its layer lies on it (the smaller one is what shows).
"""

from __future__ import annotations

from dataclasses import dataclass

from shapely import STRtree
from shapely.ops import unary_union

# (key, value or None for any) -> (semantic class, material name); first match wins.
AREA_RULES = [
    (("natural", "water"), ("water", "water")),
    (("waterway", "riverbank"), ("water", "water")),
    (("waterway", "dock"), ("water", "water")),
    (("landuse", "reservoir"), ("water", "water")),
    (("landuse", "basin"), ("water", "water")),
    (("leisure", "swimming_pool"), ("water", "water")),
    (("landuse", "forest"), ("vegetation", "forest")),
    (("natural", "wood"), ("vegetation", "forest")),
    (("leisure", "park"), ("vegetation", "park")),
    (("leisure", "garden"), ("vegetation", "park")),
    (("landuse", "grass"), ("vegetation", "grass")),
    (("landuse", "meadow"), ("vegetation", "grass")),
    (("landuse", "village_green"), ("vegetation", "grass")),
    (("landuse", "recreation_ground"), ("vegetation", "grass")),
    (("landuse", "cemetery"), ("vegetation", "grass")),
    (("landuse", "allotments"), ("vegetation", "grass")),
    (("natural", "scrub"), ("vegetation", "grass")),
    (("natural", "grassland"), ("vegetation", "grass")),
    (("natural", "heath"), ("vegetation", "grass")),
    (("leisure", "pitch"), ("ground", "pitch")),
    (("amenity", "parking"), ("ground", "asphalt")),
    (("landuse", "residential"), ("ground", "residential")),
    (("landuse", "commercial"), ("ground", "commercial")),
    (("landuse", "retail"), ("ground", "commercial")),
    (("landuse", "industrial"), ("ground", "industrial")),
    (("landuse", "railway"), ("ground", "industrial")),
    (("landuse", "construction"), ("ground", "construction")),
    (("landuse", "brownfield"), ("ground", "construction")),
]
MATERIALS = {
    "water": (0.12, 0.25, 0.42),
    "forest": (0.16, 0.32, 0.14),
    "park": (0.3, 0.5, 0.22),
    "grass": (0.38, 0.58, 0.26),
    "pitch": (0.3, 0.55, 0.3),
    "asphalt": (0.3, 0.3, 0.31),
    "residential": (0.55, 0.53, 0.5),
    "commercial": (0.58, 0.54, 0.52),
    "industrial": (0.5, 0.49, 0.5),
    "construction": (0.55, 0.48, 0.38),
}
# Heights of the flat areas' surfaces above the ground plane (z = 0), by class: later ones on top.
LAYER = {"ground": 0.004, "vegetation": 0.008, "water": 0.012}


@dataclass(frozen=True)
class AreaKind:
    cls: str
    material: str

    @property
    def has_trees(self) -> bool:
        return self.material in ("forest", "park")


def area_kind(tags: dict) -> AreaKind | None:
    if "building" in tags and tags["building"] != "no":
        return None
    for (key, value), (cls, material) in AREA_RULES:
        if tags.get(key) == value:
            return AreaKind(cls, material)
    return None


def drawn_surfaces(polygons: list, classes: list[str]) -> list:
    """The surface to draw of each area: its polygon minus the smaller areas of its layer on it."""
    out = list(polygons)
    tree = STRtree(polygons) if polygons else None
    for i, (poly, cls) in enumerate(zip(polygons, classes)):
        on_top = [
            polygons[j]
            for j in tree.query(poly, predicate="intersects")
            if j != i and classes[j] == cls and (polygons[j].area, j) < (poly.area, i)
        ]
        if on_top:
            out[i] = poly.difference(unary_union(on_top))
    return out
