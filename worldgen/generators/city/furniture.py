"""Street furniture: traffic lights, stop signs, street lights, benches and trees (meshes and placement).

Traffic lights stand at the corners of signalised intersections (an intersection that is a
``highway=traffic_signals`` node or has one within SIGNAL_RADIUS) and at every other
``highway=traffic_signals`` node. Stop signs stand on the minor approaches of unsignalised
intersections where a lower-ranked road meets a higher one, and at ``highway=stop`` nodes. Each
one stands on the right-hand kerb of the road it controls (traffic keeps right), just before the
crossing road, facing the approaching traffic. A candidate spot inside a building footprint is moved
(further back, or further from the kerb); one that finds no free spot is dropped and counted.

Meshes face +x (the side drivers see) and stand on z = 0 at the origin; a placement's yaw turns
+x towards the traffic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
import trimesh
from shapely import STRtree
from shapely.geometry import LineString

from .roads import Intersection, Street

SIGNAL_RADIUS = 30.0  # m: signals this close to an intersection make it signalised
KERB_GAP = 0.7  # m from the carriageway edge to a pole
STOP_RADIUS = 30.0  # m: a tagged stop node this close to an intersection replaces the automatic signs


@dataclass(frozen=True)
class Placement:
    kind: str  # class name: traffic_light, stop_sign, street_light, bench, tree
    xy: np.ndarray
    yaw: float  # radians, +x of the mesh turned to this heading
    anchor: str  # what it belongs to: "n<node id>" (intersection or tagged node) or "w<way id>"


def _cylinder(r, h, sections=8, z0=0.0):
    m = trimesh.creation.cylinder(radius=r, height=h, sections=sections)
    m.apply_translation((0, 0, z0 + h / 2))
    return m


def _box(ex, centre):
    m = trimesh.creation.box(extents=ex)
    m.apply_translation(centre)
    return m


def traffic_light_mesh() -> trimesh.Trimesh:
    return trimesh.util.concatenate([_cylinder(0.07, 3.2), _box((0.3, 0.35, 1.0), (0.15, 0, 3.0))])


def stop_sign_mesh() -> trimesh.Trimesh:
    plate = trimesh.creation.cylinder(radius=0.4, height=0.03, sections=8)  # an octagon
    plate.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (0, 1, 0)))
    plate.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 8, (1, 0, 0)))
    plate.apply_translation((0.06, 0, 2.1))
    return trimesh.util.concatenate([_cylinder(0.04, 2.1), plate])


def street_light_mesh() -> trimesh.Trimesh:
    return trimesh.util.concatenate(
        [_cylinder(0.08, 6.0), _box((1.2, 0.12, 0.12), (0.6, 0, 6.0)), _box((0.5, 0.25, 0.15), (1.1, 0, 5.9))]
    )


def bench_mesh() -> trimesh.Trimesh:
    return trimesh.util.concatenate(
        [
            _box((0.45, 1.6, 0.06), (0, 0, 0.45)),
            _box((0.06, 1.6, 0.45), (-0.22, 0, 0.7)),
            _box((0.4, 0.06, 0.45), (0, 0.7, 0.22)),
            _box((0.4, 0.06, 0.45), (0, -0.7, 0.22)),
        ]
    )


def tree_mesh(rng: np.random.Generator) -> trimesh.Trimesh:
    h = rng.uniform(5.0, 14.0)
    crown = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
    r = h * rng.uniform(0.18, 0.3)
    crown.apply_scale((r, r, r * rng.uniform(1.0, 1.5)))
    crown.apply_translation((0, 0, h - r))
    return trimesh.util.concatenate([_cylinder(0.12 + 0.01 * h, h - r, sections=6), crown])


class Blockers:
    """Building footprints (and anything else furniture must not stand in), with a spatial index."""

    def __init__(self, polygons: list):
        self.polygons = list(polygons)
        self.tree = STRtree(self.polygons) if self.polygons else None

    def blocked(self, xy: np.ndarray, clearance: float = 0.3) -> bool:
        if self.tree is None:
            return False
        p = shapely.Point(xy)
        return len(self.tree.query(p, predicate="dwithin", distance=clearance)) > 0


def _right(travel: np.ndarray) -> np.ndarray:
    return np.array([travel[1], -travel[0]])


def _corner(inter: Intersection, i: int, blockers: Blockers, kind: str) -> Placement | None:
    """A pole on the right kerb of approach i, before the crossing roads, facing its traffic."""
    ap = inter.approaches[i]
    d = ap.direction  # away from the node; traffic on this approach travels along -d
    others = [a.street.width for j, a in enumerate(inter.approaches) if j != i]
    setback = max(others) / 2 + 1.0
    lateral = ap.street.width / 2 + KERB_GAP
    for extra_back in (0.0, 2.0, 4.0, -1.0, 6.0):
        for extra_side in (0.0, -0.3, 1.0, 2.0, -0.6):
            xy = inter.xy + d * (setback + extra_back) + _right(-d) * (lateral + extra_side)
            if not blockers.blocked(xy):
                return Placement(kind, xy, math.atan2(d[1], d[0]), f"n{inter.node}")
    return None


def _at_node(
    xy: np.ndarray, street: Street, node_index: int, travel_sign: int, blockers: Blockers, kind: str, anchor: str
) -> Placement | None:
    """A pole on the right kerb at a way's node, for traffic moving along the way (+1) or against it (-1)."""
    pts = street.xy
    a, b = pts[max(node_index - 1, 0)], pts[min(node_index + 1, len(pts) - 1)]
    t = (b - a) * travel_sign
    n = np.linalg.norm(t)
    if n < 1e-9:
        return None
    t = t / n
    for extra in (0.0, -0.3, 1.0, 2.0):
        p = xy + _right(t) * (street.width / 2 + KERB_GAP + extra)
        if not blockers.blocked(p):
            return Placement(kind, p, math.atan2(-t[1], -t[0]), anchor)
    return None


@dataclass
class SignCounts:
    traffic_lights: int = 0
    stop_signs: int = 0
    dropped_in_buildings: int = 0


def signs(
    junctions: list[Intersection], items: list[Street], tagged_nodes, frame, blockers: Blockers
) -> tuple[list[Placement], SignCounts]:
    """Traffic lights and stop signs for the whole map (culling happens later, by position)."""
    counts = SignCounts()
    out: list[Placement] = []
    where: dict[int, list[tuple[Street, int]]] = {}  # node id -> [(road, index along it)]
    for s in items:
        if s.kind == "road":
            for k, ref in enumerate(s.refs):
                where.setdefault(int(ref), []).append((s, k))
    signal_xy = {
        n.id: frame.forward([[n.lon, n.lat]])[0] for n in tagged_nodes if n.tags.get("highway") == "traffic_signals"
    }
    stop_xy = {n.id: frame.forward([[n.lon, n.lat]])[0] for n in tagged_nodes if n.tags.get("highway") == "stop"}
    junction_nodes = {j.node for j in junctions}

    def near(points: dict, xy, radius) -> bool:
        return any(np.linalg.norm(p - xy) <= radius for p in points.values())

    def add(p: Placement | None):
        if p is None:
            counts.dropped_in_buildings += 1
            return
        out.append(p)
        if p.kind == "traffic_light":
            counts.traffic_lights += 1
        else:
            counts.stop_signs += 1

    for j in junctions:
        signalised = j.node in signal_xy or near(signal_xy, j.xy, SIGNAL_RADIUS)
        if signalised:
            for i in range(len(j.approaches)):
                add(_corner(j, i, blockers, "traffic_light"))
            continue
        if near(stop_xy, j.xy, STOP_RADIUS):
            continue
        ranks = [a.street.rank for a in j.approaches]
        for i, r in enumerate(ranks):
            if r < max(ranks):
                add(_corner(j, i, blockers, "stop_sign"))
    for node_id, xy in signal_xy.items():  # signals not at (or near) an intersection's corners
        if node_id in junction_nodes or any(np.linalg.norm(j.xy - xy) <= SIGNAL_RADIUS for j in junctions):
            continue
        for street, k in where.get(node_id, [])[:1]:
            direction = street.tags.get("traffic_signals:direction") or street.tags.get("direction")
            node_tags = next((n.tags for n in tagged_nodes if n.id == node_id), {})
            direction = node_tags.get("traffic_signals:direction", node_tags.get("direction", direction))
            signs_ = (1,) if direction == "forward" else (-1,) if direction == "backward" else (1, -1)
            for sgn in signs_:
                add(_at_node(xy, street, k, sgn, blockers, "traffic_light", f"n{node_id}"))
    for node_id, xy in stop_xy.items():
        for street, k in where.get(node_id, [])[:1]:
            node_tags = next((n.tags for n in tagged_nodes if n.id == node_id), {})
            direction = node_tags.get("direction")
            if direction not in ("forward", "backward"):  # towards the nearer intersection along the way
                ahead = [i for i in range(k + 1, len(street.refs)) if int(street.refs[i]) in junction_nodes]
                behind = [i for i in range(k - 1, -1, -1) if int(street.refs[i]) in junction_nodes]
                da = np.linalg.norm(street.xy[ahead[0]] - xy) if ahead else math.inf
                db = np.linalg.norm(street.xy[behind[0]] - xy) if behind else math.inf
                direction = "forward" if da <= db else "backward"
            add(_at_node(xy, street, k, 1 if direction == "forward" else -1, blockers, "stop_sign", f"n{node_id}"))
    return out, counts


def along(
    line: LineString,
    spacing: float,
    offset: float,
    rng: np.random.Generator,
    kind: str,
    anchor: str,
    blockers: Blockers,
    avoid=None,
) -> list[Placement]:
    """Objects every ``spacing`` metres along ``line``, alternating sides at ``offset`` from it."""
    if spacing <= 0 or line.length < 1e-6:
        return []
    out = []
    s = rng.uniform(0, spacing)
    side = 1 if rng.uniform() < 0.5 else -1
    while s < line.length:
        p0, p1 = (
            np.asarray(line.interpolate(max(s - 0.5, 0)).coords[0]),
            np.asarray(line.interpolate(min(s + 0.5, line.length)).coords[0]),
        )
        t = p1 - p0
        n = np.linalg.norm(t)
        if n > 1e-9:
            t /= n
            normal = np.array([-t[1], t[0]]) * side
            xy = np.asarray(line.interpolate(s).coords[0]) + normal * offset
            free = not blockers.blocked(xy, 0.5) and (avoid is None or not avoid.contains(shapely.Point(xy)))
            if free:  # +x towards the path: benches face it, lamps reach over it
                out.append(Placement(kind, xy, math.atan2(-normal[1], -normal[0]), anchor))
        s += spacing
        side = -side
    return out
