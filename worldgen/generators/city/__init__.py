"""City generator: an OpenStreetMap extract becomes a 3-D city with semantic classes.

Pipeline (one module per step): osm (parse with pyosmium, cached per process) -> projection
(lat/lon to a local metric frame) -> the map: building footprints, streets, the road graph and
its intersections, areas, traffic lights and stop signs (cached per process per crop, since it
does not depend on the scene) -> per scene: the camera preset, the region it can see, and the
meshes of everything in that region (buildings and roofs, rooftop clutter, street surfaces,
areas, trees, furniture, vehicles), drawn from explicit per-feature random streams.

Scene *i* is a pure function of (spec, i): each building, area and path draws from a stream keyed
by (seed, i, what, OSM id), so what the camera sees does not change what any building looks like,
and culling (``cull = true``) only leaves out what no frame can see.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass, field

import numpy as np
from shapely import STRtree
from shapely.geometry import LineString, Point, Polygon

from ...randomness import draw, scene_rng
from ...scene import Material, Scene, SceneObject
from ...spec import CitySpec, Spec
from ..common import STREAM_CAMERA, STREAM_LAYOUT, make_sun
from . import areas as area_mod
from .buildings import CLUTTER_KINDS, building_meshes, building_shape, clutter_mesh, is_building, sample_in
from .cameras import city_camera, visible_region
from .furniture import (
    Blockers,
    SignCounts,
    along,
    bench_mesh,
    signs,
    stop_sign_mesh,
    street_light_mesh,
    traffic_light_mesh,
    tree_mesh,
)
from .osm import OsmData, read_osm
from .polygons import AreaCounts, collect_areas, flat_mesh, parts, slab_mesh
from .projection import LocalFrame
from .roads import PEDESTRIAN, intersections, lane_markings, streets, surfaces
from .vehicles import vehicles

log = logging.getLogger("worldgen.city")

# The dataset-wide class table: id k is CLASSES[k]. Id 0 (background) is the sky: nothing was hit.
CLASSES = [
    "background",
    "ground",
    "building",
    "roof",
    "rooftop_clutter",
    "road",
    "sidewalk",
    "path",
    "railway",
    "water",
    "vegetation",
    "tree",
    "traffic_light",
    "stop_sign",
    "street_light",
    "bench",
    "vehicle",
]

STREAM_BUILDINGS, STREAM_AREAS, STREAM_FURNITURE, STREAM_VEHICLES = 10, 11, 12, 13
# Top of each flat street surface above the ground plane (m); sidewalks are kerb-high slabs.
SURFACE_Z = {"road": 0.03, "path": 0.035, "railway": 0.045, "sidewalk": 0.12, "rails": 0.16}
WALL_COLOURS = [
    (0.78, 0.74, 0.66),
    (0.72, 0.62, 0.5),
    (0.85, 0.83, 0.78),
    (0.6, 0.45, 0.38),
    (0.7, 0.7, 0.72),
    (0.88, 0.8, 0.62),
    (0.55, 0.58, 0.6),
]
ROOF_COLOURS = {
    "flat": [(0.32, 0.32, 0.33), (0.42, 0.41, 0.4), (0.25, 0.26, 0.27)],
    "pitched": [(0.55, 0.22, 0.16), (0.3, 0.3, 0.32), (0.35, 0.5, 0.42), (0.45, 0.3, 0.22)],
}
SURFACE_COLOURS = {
    "road": (0.22, 0.22, 0.23),
    "sidewalk": (0.62, 0.6, 0.57),
    "path": (0.6, 0.55, 0.45),
    "railway": (0.38, 0.34, 0.3),
    "rails": (0.55, 0.55, 0.58),
    "ground": (0.5, 0.49, 0.46),
}
FURNITURE = {
    "traffic_light": (traffic_light_mesh, (0.15, 0.15, 0.12)),
    "stop_sign": (stop_sign_mesh, (0.75, 0.05, 0.05)),
    "street_light": (street_light_mesh, (0.35, 0.36, 0.38)),
    "bench": (bench_mesh, (0.45, 0.3, 0.18)),
}


def class_names(spec: Spec) -> list[str]:
    """The fixed city class table (docs/FORMAT.md, "City classes")."""
    return list(CLASSES)


def feature_rng(seed: int, index: int, stream: int, key: int) -> np.random.Generator:
    """The generator of one feature (building, area, path, car) of scene ``index``."""
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(index, stream, key)))


def osm_key(kind: str, osm_id: int) -> int:
    """A non-negative stream key, unique per OSM element (hand-made files may use negative ids)."""
    return ((abs(int(osm_id)) * 2 + (osm_id < 0)) * 3) + {"n": 0, "w": 1, "r": 2}[kind]


@dataclass
class CityMap:
    """Everything about the city that does not depend on the scene: built once per process per crop."""

    osm: OsmData
    frame: LocalFrame
    crop: Polygon
    streets: list  # Street, whole, touching the crop
    junctions: list  # Intersection inside the crop
    footprints: list  # (kind, id, tags, polygon) of buildings touching the crop
    areas: list  # (kind, id, tags, polygon clipped to the crop, AreaKind)
    building_counts: AreaCounts
    area_counts: AreaCounts
    placements: list  # traffic lights and stop signs (Placement)
    sign_counts: SignCounts
    blockers: Blockers  # building footprints
    paved: STRtree  # street buffers: trees are not planted on them
    paved_polys: list
    surfaces: list = field(default_factory=list)  # drawn surface of each of ``areas`` (areas.drawn_surfaces)


def crop_and_frame(city: CitySpec, osm: OsmData) -> tuple[LocalFrame, Polygon]:
    """The local frame (centred on the crop) and the crop polygon in it."""
    if city.center is not None:
        lat, lon = city.center
        frame = LocalFrame(lat, lon)
        return frame, Point(0.0, 0.0).buffer(city.radius, quad_segs=32)
    x0, y0, x1, y1 = city.bbox if city.bbox is not None else osm.bounds
    frame = LocalFrame((y0 + y1) / 2, (x0 + x1) / 2)
    s = np.linspace(0.0, 1.0, 33)
    ring = np.concatenate(
        [
            np.column_stack([x0 + (x1 - x0) * s, np.full_like(s, y0)]),
            np.column_stack([np.full_like(s, x1), y0 + (y1 - y0) * s]),
            np.column_stack([x1 - (x1 - x0) * s, np.full_like(s, y1)]),
            np.column_stack([np.full_like(s, x0), y1 - (y1 - y0) * s]),
        ]
    )
    return frame, Polygon(frame.forward(ring))


def city_map(city: CitySpec) -> CityMap:
    return _city_map(city.osm, city.bbox, city.center, city.radius, float(city.lane_width))


@functools.lru_cache(maxsize=4)
def _city_map(source: str, bbox, center, radius, lane_width: float) -> CityMap:
    osm = read_osm(source)
    probe = CitySpec(osm=source, bbox=bbox, center=center, radius=radius)
    frame, crop = crop_and_frame(probe, osm)
    bcounts = AreaCounts()
    footprints = []
    for kind, osm_id, tags, poly in collect_areas(osm, frame, is_building, bcounts):
        if poly.intersects(crop):
            footprints.append((kind, osm_id, tags, poly))
        else:
            bcounts.outside += 1
    bcounts.built = len(footprints)
    acounts = AreaCounts()
    found = []
    for kind, osm_id, tags, poly in collect_areas(osm, frame, lambda t: area_mod.area_kind(t) is not None, acounts):
        clipped = poly.intersection(crop)
        if parts(clipped):
            found.append((kind, osm_id, tags, clipped, area_mod.area_kind(tags)))
        else:
            acounts.outside += 1
    acounts.built = len(found)
    all_streets = streets(osm, frame, lane_width)
    near = [s for s in all_streets if s.line.intersects(crop)]
    junctions = [j for j in intersections(all_streets) if crop.contains(Point(j.xy))]
    blockers = Blockers([fp[3] for fp in footprints])
    placements, sign_counts = signs(junctions, all_streets, osm.nodes, frame, blockers)
    placements = [p for p in placements if crop.contains(Point(p.xy))]
    paved = [s.line.buffer(s.width / 2 + (1.5 if s.kind == "road" else 0.5), quad_segs=2) for s in near]
    log.info("city %s: %s", source, bcounts.summary("buildings"))
    if bcounts.invalid:
        log.warning(
            "city %s: %d building footprints dropped as invalid even after repair: %s",
            source,
            bcounts.invalid,
            [f"{k}{i}" for k, i, why in bcounts.dropped_ids if why == "invalid"][:20],
        )
    drawn = area_mod.drawn_surfaces([a[3] for a in found], [a[4].cls for a in found])
    return CityMap(
        osm,
        frame,
        crop,
        near,
        junctions,
        footprints,
        found,
        bcounts,
        acounts,
        placements,
        sign_counts,
        blockers,
        STRtree(paved) if paved else None,
        paved,
        drawn,
    )


@dataclass
class CityReport:
    """What one scene holds and what was left out, for logs, tests and the benchmark."""

    buildings: AreaCounts
    areas: AreaCounts
    signs: SignCounts
    culled_buildings: int = 0
    objects: dict = field(default_factory=dict)  # class name -> object count


def _pose(xy, yaw: float = 0.0, z: float = 0.0) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, xy[0]], [s, c, 0, xy[1]], [0, 0, 1, z], [0, 0, 0, 1]], dtype=np.float64)


def _free_spot(m: CityMap, xy, clearance: float = 0.5) -> bool:
    if m.blockers.blocked(xy, clearance):
        return False
    return m.paved is None or len(m.paved.query(Point(xy), predicate="intersects")) == 0


@dataclass
class _Build:
    """One scene under construction: what every layer reads (spec, map, visible region) and the objects so far."""

    spec: Spec
    index: int
    m: CityMap
    region: Polygon
    report: CityReport
    objects: list[SceneObject] = field(default_factory=list)

    def rng(self, stream: int, kind: str, osm_id: int) -> np.random.Generator:
        return feature_rng(self.spec.dataset.seed, self.index, stream, osm_key(kind, osm_id))

    def add(
        self,
        name: str,
        mesh,
        cls: str,
        colour,
        pose=None,
        poses=None,
        dynamic: bool = False,
        roughness: float = 0.8,
        storey=None,
    ) -> None:
        """One object (none for an empty mesh), static at ``pose`` unless ``poses`` gives one per frame."""
        if mesh is None or len(mesh.faces) == 0:
            return
        if poses is None:
            poses = np.repeat((pose if pose is not None else np.eye(4))[None], self.spec.dataset.frames, axis=0)
        material = Material(cls, tuple(float(c) for c in colour), roughness, storey_height=storey)
        self.objects.append(
            SceneObject(
                name=name,
                mesh=mesh,
                poses=poses,
                instance_id=len(self.objects) + 1,
                semantic_class=CLASSES.index(cls),
                material=material,
                dynamic=dynamic,
            )
        )
        self.report.objects[cls] = self.report.objects.get(cls, 0) + 1

    def tree(self, name: str, xy, rng: np.random.Generator, turn: bool = True) -> None:
        """A tree at ``xy``: its shape, colour and (``turn``) heading drawn from ``rng``, in that order."""
        mesh, colour = tree_mesh(rng), _tree_colour(rng)
        self.add(name, mesh, "tree", colour, _pose(xy, rng.uniform(0, 2 * math.pi) if turn else 0.0))

    def furniture(self, name: str, kind: str, xy, yaw: float) -> None:
        self.add(name, self.shared[kind], kind, FURNITURE[kind][1], _pose(xy, yaw))

    @functools.cached_property
    def shared(self) -> dict:
        """One mesh per furniture kind, shared by every instance of it."""
        return {kind: make() for kind, (make, _) in FURNITURE.items()}


def _buildings(b: _Build) -> None:
    """Walls, roofs and the clutter on flat roofs of every footprint in view."""
    city = b.spec.generator.city
    for kind, osm_id, tags, poly in b.m.footprints:
        if not poly.intersects(b.region):
            b.report.culled_buildings += 1
            continue
        rng = b.rng(STREAM_BUILDINGS, kind, osm_id)
        shape = building_shape(poly, tags, city, rng)
        o = np.asarray(poly.centroid.coords[0])
        walls, roof = building_meshes(poly, shape, o)
        tag = f"{kind}{osm_id}"
        b.add(
            f"building_{tag}",
            walls,
            "building",
            WALL_COLOURS[int(rng.integers(len(WALL_COLOURS)))],
            _pose(o),
            storey=shape.storey,
        )
        palette = ROOF_COLOURS["flat" if shape.roof_shape == "flat" else "pitched"]
        b.add(f"roof_{tag}", roof, "roof", palette[int(rng.integers(len(palette)))], _pose(o))
        if shape.roof_shape == "flat":
            deck = poly.buffer(-0.8)
            n = int(rng.poisson(draw(city.clutter_density, rng) * deck.area)) if not deck.is_empty else 0
            for k, xy in enumerate(sample_in(deck, n, rng)):
                item = CLUTTER_KINDS[int(rng.integers(len(CLUTTER_KINDS)))]
                b.add(
                    f"clutter_{tag}_{k}_{item}",
                    clutter_mesh(item, rng),
                    "rooftop_clutter",
                    (0.62, 0.63, 0.65),
                    _pose(xy, rng.uniform(0, 2 * math.pi), shape.eaves),
                )


def _areas(b: _Build) -> None:
    """Ground areas (water, grass, forest ...) and the trees of forests and parks."""
    city = b.spec.generator.city
    for (kind, osm_id, _tags, poly, akind), surface in zip(b.m.areas, b.m.surfaces):
        rng = b.rng(STREAM_AREAS, kind, osm_id)
        seen = surface.intersection(b.region)
        if parts(seen):
            o = np.asarray(seen.centroid.coords[0])
            b.add(
                f"{akind.material}_{kind}{osm_id}",
                flat_mesh(seen, area_mod.LAYER[akind.cls], o),
                akind.cls,
                area_mod.MATERIALS[akind.material],
                _pose(o),
            )
        if akind.has_trees:
            density = draw(city.forest_tree_density if akind.material == "forest" else city.park_tree_density, rng)
            pts = sample_in(poly, int(rng.poisson(density * poly.area)), rng)
            for k, xy in enumerate(pts):
                tree_rng = np.random.default_rng(rng.integers(2**63))
                if b.region.contains(Point(xy)) and _free_spot(b.m, xy, 1.0):
                    b.tree(f"tree_{kind}{osm_id}_{k}", xy, tree_rng)


def _street_surfaces(b: _Build) -> None:
    """Road, sidewalk, path and railway surfaces (each connected piece one object), then the lane markings."""
    surf = surfaces(b.m.streets, b.spec.generator.city.sidewalk_width, b.region)
    for cls, geom in (
        ("road", surf.road),
        ("sidewalk", surf.sidewalk),
        ("path", surf.path),
        ("railway", surf.rail),
        ("rails", surf.rails),
    ):
        for k, piece in enumerate(parts(geom)):
            o = np.asarray(piece.centroid.coords[0])
            z = SURFACE_Z[cls]
            mesh = slab_mesh(piece, 0.0, z, o) if cls in ("sidewalk", "rails") else flat_mesh(piece, z, o)
            b.add(f"{cls}_{k}", mesh, "railway" if cls == "rails" else cls, SURFACE_COLOURS[cls], _pose(o))
    # painted a few millimetres above the asphalt; one object, since its pieces never overlap
    paint = lane_markings(b.m.streets, b.region, b.m.junctions)
    if paint is not None and parts(paint):
        o = np.asarray(b.region.centroid.coords[0])
        b.add(
            "road_markings",
            flat_mesh(paint, SURFACE_Z["road"] + 0.004, o),
            "road",
            (0.8, 0.8, 0.75),
            _pose(o),
            roughness=0.5,
        )


def _signals(b: _Build) -> None:
    """Traffic lights and stop signs, placed on the map."""
    seen_anchor: dict[str, int] = {}
    for p in b.m.placements:
        if b.region.contains(Point(p.xy)):
            k = seen_anchor[p.anchor + p.kind] = seen_anchor.get(p.anchor + p.kind, -1) + 1
            b.furniture(f"{p.kind}_{p.anchor}_{k}", p.kind, p.xy, p.yaw)


def _path_furniture(b: _Build) -> None:
    """Street lights and benches along pedestrian paths, and trees along footways."""
    city = b.spec.generator.city
    for s in b.m.streets:
        if s.kind != "path" or s.cls not in PEDESTRIAN or not s.line.intersects(b.region):
            continue
        rng = b.rng(STREAM_FURNITURE, "w", s.way_id)
        lamps = along(
            s.line,
            draw(city.street_light_spacing, rng),
            s.width / 2 + 0.5,
            rng,
            "street_light",
            f"w{s.way_id}",
            b.m.blockers,
        )
        benches = along(
            s.line, draw(city.bench_spacing, rng), s.width / 2 + 0.7, rng, "bench", f"w{s.way_id}", b.m.blockers
        )
        trees = (
            along(
                s.line,
                draw(city.footway_tree_spacing, rng),
                s.width / 2 + 2.0,
                rng,
                "tree",
                f"w{s.way_id}",
                b.m.blockers,
            )
            if s.cls == "footway"
            else []
        )
        for k, p in enumerate(lamps + benches):
            if b.region.contains(Point(p.xy)):
                b.furniture(f"{p.kind}_{p.anchor}_{k}", p.kind, p.xy, p.yaw)
        for k, p in enumerate(trees):
            tree_rng = np.random.default_rng(rng.integers(2**63))
            if b.region.contains(Point(p.xy)) and _free_spot(b.m, p.xy, 1.0):
                b.tree(f"tree_{p.anchor}_{k}", p.xy, tree_rng, turn=False)


def _mapped_nodes(b: _Build) -> None:
    """Lamps, benches and trees the map has as nodes."""
    for node in b.m.osm.nodes:
        kind = {"street_lamp": "street_light", "bench": "bench", "tree": "tree"}.get(
            node.tags.get("highway") or node.tags.get("amenity") or node.tags.get("natural")
        )
        if kind is None:
            continue
        xy = b.m.frame.forward([[node.lon, node.lat]])[0]
        if not b.region.contains(Point(xy)) or b.m.blockers.blocked(xy, 0.3):
            continue
        rng = b.rng(STREAM_FURNITURE, "n", node.id)
        if kind == "tree":
            b.tree(f"tree_n{node.id}", xy, rng)
        else:
            b.furniture(f"{kind}_n{node.id}", kind, xy, rng.uniform(0, 2 * math.pi))


def _vehicles(b: _Build) -> None:
    """Cars, chosen on the whole crop (independent of the camera), then culled by their paths."""
    ds, city = b.spec.dataset, b.spec.generator.city
    count = draw(city.vehicles, scene_rng(ds.seed, b.index, STREAM_LAYOUT))
    roads_in_crop = [s for s in b.m.streets if s.kind == "road"]
    keep_zone = b.region.buffer(6.0)
    for car in vehicles(
        roads_in_crop,
        count,
        city.vehicle_speed,
        ds.frames,
        ds.fps,
        lambda k: feature_rng(ds.seed, b.index, STREAM_VEHICLES, k),
    ):
        path = LineString(car.poses[:, :2, 3]) if ds.frames > 1 else Point(car.poses[0, :2, 3])
        if keep_zone.intersects(path):
            b.add(car.name, car.mesh, "vehicle", car.colour, poses=car.poses, dynamic=True, roughness=0.3)


# The layers in the order they are built: instance ids follow it.
LAYERS = (_buildings, _areas, _street_surfaces, _signals, _path_furniture, _mapped_nodes, _vehicles)


def build_city(spec: Spec, index: int) -> tuple[Scene, CityReport]:
    """Scene ``index`` and its report: the ground of the region in view, then every layer in turn."""
    ds, city = spec.dataset, spec.generator.city
    m = city_map(city)
    camera = city_camera(spec, index, m.streets, m.crop, scene_rng(ds.seed, index, STREAM_CAMERA))
    region = m.crop.intersection(visible_region(camera, city.view_distance)) if city.cull else m.crop
    region = region if not region.is_empty else m.crop.centroid.buffer(1.0)
    b = _Build(
        spec, index, m, region, CityReport(buildings=m.building_counts, areas=m.area_counts, signs=m.sign_counts)
    )
    origin = np.asarray(region.centroid.coords[0])
    b.add("ground", flat_mesh(region, 0.0, origin), "ground", SURFACE_COLOURS["ground"], _pose(origin))
    for layer in LAYERS:
        layer(b)
    scene = Scene(
        index=index,
        seed=ds.seed,
        fps=ds.fps,
        frames=ds.frames,
        objects=b.objects,
        cameras=[camera],
        lights=[make_sun(spec, index)],
        class_names=class_names(spec),
        background_color=tuple(spec.render.background),
    )
    return scene, b.report


def _tree_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    g = rng.uniform(0.3, 0.5)
    return (g * rng.uniform(0.35, 0.6), g, g * rng.uniform(0.2, 0.4))


def generate(spec: Spec, index: int) -> Scene:
    scene, report = build_city(spec, index)
    log.info(
        "city scene %d: %d objects %s; %d buildings culled (not in view)",
        index,
        len(scene.objects),
        report.objects,
        report.culled_buildings,
    )
    return scene


__all__ = ["CLASSES", "CityMap", "CityReport", "build_city", "city_map", "class_names", "generate"]
