"""Streets from ``highway=*`` and ``railway=*`` ways: centrelines, surfaces and the road graph.

Widths come from ``width``, else ``lanes`` x lane width, else the class default (ROAD_WIDTH,
PATH_WIDTH). Surfaces are shapely buffers of the centrelines, unioned per kind: road (vehicular
classes), sidewalk (beside roads tagged ``sidewalk=both/left/right/yes`` or ``sidewalk:*=yes``),
path (footways, cycleways, paths, pedestrian streets; not where a road is), railway (track beds,
and the rails on them; tram tracks are rails only, laid in the street).
Tunnels, negative layers and indoor corridors are skipped (underground); bridges lie on the ground.

The road graph has the vehicular ways' nodes as vertices and their consecutive node pairs as
edges (deduplicated, so two ways sharing a segment count it once). An intersection is a node with
three or more distinct incident segments: a T or X junction, three or more way ends meeting, or a
way ending on another's middle. Two ways joined end to end (degree 2) are a continuation, not an
intersection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely.geometry import LineString
from shapely.ops import unary_union

from .buildings import parse_length, parse_number
from .osm import OsmData
from .projection import LocalFrame

# Carriageway width (m) by highway class, and a rank for "major meets minor" (higher = major).
ROAD_WIDTH = {
    "motorway": 11.0,
    "trunk": 10.0,
    "primary": 9.0,
    "secondary": 8.0,
    "tertiary": 7.0,
    "unclassified": 6.0,
    "residential": 6.0,
    "living_street": 5.0,
    "service": 4.0,
    "road": 6.0,
    "motorway_link": 5.0,
    "trunk_link": 5.0,
    "primary_link": 5.0,
    "secondary_link": 5.0,
    "tertiary_link": 5.0,
    "busway": 4.0,
    "track": 3.0,
}
ROAD_RANK = {
    "motorway": 6,
    "trunk": 5,
    "primary": 4,
    "secondary": 3,
    "tertiary": 2,
    "motorway_link": 4,
    "trunk_link": 4,
    "primary_link": 3,
    "secondary_link": 2,
    "tertiary_link": 1,
}
PATH_WIDTH = {"footway": 2.0, "cycleway": 2.0, "path": 1.5, "pedestrian": 5.0, "steps": 2.0, "bridleway": 2.0}
PEDESTRIAN = ("footway", "pedestrian", "path", "steps")
RAIL_WIDTH = {
    "rail": 3.2,
    "light_rail": 3.0,
    "tram": 2.6,
    "narrow_gauge": 2.6,
    "subway": 3.0,
    "monorail": 1.5,
    "funicular": 2.6,
}
RAIL_GAUGE = {
    "rail": 1.524,
    "light_rail": 1.435,
    "tram": 1.0,
    "narrow_gauge": 1.0,
    "subway": 1.524,
    "monorail": 0.0,
    "funicular": 1.0,
}


@dataclass(frozen=True)
class Street:
    way_id: int
    kind: str  # "road", "path" or "rail"
    cls: str  # highway / railway value
    line: LineString  # local frame centreline
    refs: np.ndarray  # node ids along the line
    xy: np.ndarray  # (n, 2) node positions
    width: float
    sidewalk: tuple[bool, bool]  # (left, right) of the way's direction
    oneway: bool
    tags: dict

    @property
    def rank(self) -> int:
        return ROAD_RANK.get(self.cls, 0)

    def along(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(point, unit tangent) at arc length ``s`` (clamped to the line) along the centreline."""
        line = self.line
        s = float(np.clip(s, 0.0, line.length))
        p = np.asarray(line.interpolate(s).coords[0])
        a = np.asarray(line.interpolate(max(s - 0.5, 0.0)).coords[0])
        b = np.asarray(line.interpolate(min(s + 0.5, line.length)).coords[0])
        t = b - a
        n = np.linalg.norm(t)
        return p, (t / n if n > 1e-12 else np.array([1.0, 0.0]))


def _underground(tags: dict) -> bool:
    layer = parse_number(tags.get("layer"))
    return (
        tags.get("tunnel", "no") not in ("no", "")
        or (layer is not None and layer < 0)
        or tags.get("indoor") == "yes"
        or tags.get("location") == "underground"
    )


def _sidewalks(tags: dict) -> tuple[bool, bool]:
    both = tags.get("sidewalk") in ("both", "yes") or tags.get("sidewalk:both") == "yes"
    left = both or tags.get("sidewalk") == "left" or tags.get("sidewalk:left") == "yes"
    right = both or tags.get("sidewalk") == "right" or tags.get("sidewalk:right") == "yes"
    return left, right


def street_kind(tags: dict) -> tuple[str, str] | None:
    """("road"/"path"/"rail", class) of a way, or None if it is not a surface street."""
    if _underground(tags) or tags.get("area") == "yes":
        return None
    hw, rw = tags.get("highway"), tags.get("railway")
    if hw in ROAD_WIDTH:
        return "road", hw
    if hw in PATH_WIDTH:
        return "path", hw
    if rw in RAIL_WIDTH:
        return "rail", rw
    return None


def streets(osm: OsmData, frame: LocalFrame, lane_width: float) -> list[Street]:
    """Every surface street of the file, whole (cropping happens on the surfaces)."""
    out = []
    for way in osm.ways.values():
        kind = street_kind(way.tags)
        if kind is None or len(way.refs) < 2:
            continue
        xy = frame.forward(way.lonlat)
        keep = np.isfinite(xy).all(axis=1)
        # a way cut by the extract keeps its longest run of known nodes
        runs = np.split(np.arange(len(xy)), np.flatnonzero(np.diff(keep.astype(int)) != 0) + 1)
        runs = [r for r in runs if keep[r[0]] and len(r) >= 2]
        if not runs:
            continue
        run = max(runs, key=len)
        tags = way.tags
        default = ROAD_WIDTH.get(kind[1]) or PATH_WIDTH.get(kind[1]) or RAIL_WIDTH.get(kind[1])
        width = parse_length(tags.get("width"))
        lanes = parse_number(tags.get("lanes"))
        if kind[0] == "rail":
            width = default
        elif width is None or width <= 0:
            width = lanes * lane_width if kind[0] == "road" and lanes is not None and lanes > 0 else default
        out.append(
            Street(
                way.id,
                kind[0],
                kind[1],
                LineString(xy[run]),
                way.refs[run],
                xy[run],
                float(width),
                _sidewalks(tags) if kind[0] == "road" else (False, False),
                tags.get("oneway") in ("yes", "1", "true") or tags.get("junction") == "roundabout",
                tags,
            )
        )
    return out


@dataclass
class Surfaces:
    road: object
    sidewalk: object
    path: object
    rail: object
    rails: object  # the rails themselves: thin strips on the track beds


def surfaces(items: list[Street], sidewalk_width: float, region) -> Surfaces:
    """Unioned surface polygons within ``region`` (a shapely polygon), layered road > sidewalk > path."""
    near = [s for s in items if s.line.intersects(region)]
    road = unary_union([s.line.buffer(s.width / 2, quad_segs=4) for s in near if s.kind == "road"])
    walks = []
    for s in near:
        left, right = s.sidewalk
        if left:
            walks.append(s.line.buffer(s.width / 2 + sidewalk_width, quad_segs=2, single_sided=True))
        if right:
            walks.append(s.line.buffer(-(s.width / 2 + sidewalk_width), quad_segs=2, single_sided=True))
    sidewalk = unary_union(walks).difference(road)
    path = unary_union([s.line.buffer(s.width / 2, quad_segs=4) for s in near if s.kind == "path"])
    path = path.difference(road).difference(sidewalk)
    rails = [s for s in near if s.kind == "rail"]
    bed = unary_union([s.line.buffer(s.width / 2, quad_segs=4) for s in rails if s.cls != "tram"])  # trams: rails only
    steel = []
    for s in rails:
        g = RAIL_GAUGE[s.cls] / 2
        for side in (g,) if g == 0 else (g, -g):
            off = s.line.offset_curve(side) if side else s.line
            if not off.is_empty:
                steel.append(off.buffer(0.04, quad_segs=1, cap_style="flat"))
    clip = region.buffer(1.0)
    return Surfaces(*(g.intersection(clip) for g in (road, sidewalk, path, bed, unary_union(steel))))


@dataclass(frozen=True)
class Approach:
    """One road leaving an intersection: its unit direction away from the node and its street."""

    direction: np.ndarray
    street: Street


@dataclass(frozen=True)
class Intersection:
    node: int
    xy: np.ndarray
    approaches: tuple  # Approach per distinct incident segment


def road_graph(items: list[Street]) -> tuple[dict, dict]:
    """(incident, position): node id -> {neighbour node id: Street}, node id -> xy, vehicular roads only."""
    incident: dict[int, dict[int, Street]] = {}
    position: dict[int, np.ndarray] = {}
    for s in items:
        if s.kind != "road":
            continue
        for k in range(len(s.refs)):
            position[int(s.refs[k])] = s.xy[k]
        for a, b in zip(s.refs[:-1], s.refs[1:]):
            a, b = int(a), int(b)
            if a == b:
                continue
            incident.setdefault(a, {}).setdefault(b, s)
            incident.setdefault(b, {}).setdefault(a, s)
    return incident, position


def intersections(items: list[Street]) -> list[Intersection]:
    """Nodes where three or more distinct road segments meet, with their approaches."""
    incident, position = road_graph(items)
    out = []
    for node, nbrs in sorted(incident.items()):
        if len(nbrs) < 3:
            continue
        p = position[node]
        approaches = []
        for nb, street in sorted(nbrs.items()):
            d = position[nb] - p
            length = np.linalg.norm(d)
            if length > 1e-9:
                approaches.append(Approach(d / length, street))
        out.append(Intersection(node, p, tuple(approaches)))
    return out


DASH, GAP, MARKING_WIDTH = 3.0, 6.0, 0.15  # m: a dashed centre line (3 m paint, 6 m gap), 15 cm wide
MARKED = (
    "motorway",
    "trunk",
    "primary",
    "secondary",
    "tertiary",
    "unclassified",
    "residential",
    "motorway_link",
    "trunk_link",
    "primary_link",
    "secondary_link",
    "tertiary_link",
)


def lane_markings(items: list[Street], region, junctions) -> object:
    """Dashed centre lines of two-way marked roads (and lane lines of one-way roads of 2+ lanes),
    clipped to ``region``, stopping short of intersections; one polygon (union: no overlaps)."""
    from shapely.geometry import Point
    from shapely.ops import substring, unary_union

    keep_out = (
        unary_union([Point(j.xy).buffer(max(a.street.width for a in j.approaches) / 2 + 2.0) for j in junctions])
        if junctions
        else None
    )
    dashes = []
    for s in items:
        if s.kind != "road" or s.cls not in MARKED or s.width < 5.0 or not s.line.intersects(region):
            continue
        lines = [s.line]
        if s.oneway:  # lane lines between the lanes of a one-way road
            lanes = max(int(round(s.width / 3.0)), 1)
            lines = [s.line.offset_curve((k / lanes - 0.5) * s.width) for k in range(1, lanes)]
        for line in lines:
            d = 0.0
            while d < line.length:
                dashes.append(substring(line, d, min(d + DASH, line.length)))
                d += DASH + GAP
    if not dashes:
        return None
    paint = unary_union([d.buffer(MARKING_WIDTH / 2, cap_style="flat") for d in dashes if d.length > 0.1])
    paint = paint.intersection(region)
    return paint.difference(keep_out) if keep_out is not None else paint
