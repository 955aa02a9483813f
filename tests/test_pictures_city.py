"""City pictures without a renderer: area surfaces that never coincide."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from shapely.geometry import box
from shapely.ops import unary_union

from worldgen.generators.city import city_map
from worldgen.generators.city.areas import drawn_surfaces
from worldgen.spec import load_spec

SPECS = Path(__file__).resolve().parents[1] / "scenespecs"


def test_smaller_area_of_a_layer_is_cut_out_of_the_larger():
    park, lawn, pond = box(0, 0, 100, 100), box(10, 10, 20, 20), box(50, 50, 60, 60)
    park_s, lawn_s, pond_s = drawn_surfaces([park, lawn, pond], ["vegetation", "vegetation", "water"])
    assert lawn_s.equals(lawn) and pond_s.equals(pond)  # the smaller one shows; other layers untouched
    assert park_s.area == park.area - lawn.area and park_s.intersection(lawn).area == 0


def test_no_two_area_surfaces_of_a_layer_overlap_in_the_shipped_city():
    m = city_map(load_spec(SPECS / "city.toml").generator.city)
    by_layer = {}
    for (_, _, _, _, kind), surface in zip(m.areas, m.surfaces):
        by_layer.setdefault(kind.cls, []).append(surface)
    for cls, surfaces in by_layer.items():
        total = sum(s.area for s in surfaces)
        assert unary_union(surfaces).area > total - 1.0, cls  # overlaps would make the union smaller


def test_lane_markings_are_dashes_on_the_roads():
    from shapely.geometry import MultiPoint

    from worldgen.generators.city import build_city

    spec = load_spec(SPECS / "city.toml", ["dataset.frames=1"])
    scene, _ = build_city(spec, 0)
    by_name = {o.name: o for o in scene.objects}
    paint = by_name["road_markings"]
    assert scene.class_names[paint.semantic_class] == "road"
    xy = paint.mesh.vertices[:, :2] + paint.poses[0][:2, 3]
    roads = unary_union([_footprint(o) for o in scene.objects if o.name.startswith("road_") and o is not paint])
    assert roads.buffer(0.05).contains(MultiPoint(xy))  # painted on the asphalt
    top = {round(float(z), 4) for z in paint.mesh.vertices[:, 2] + paint.poses[0][2, 3]}
    road_top = max(
        float(o.mesh.vertices[:, 2].max()) for o in scene.objects if o.name.startswith("road_") and o is not paint
    )
    assert top == {round(road_top + 0.004, 4)}  # just above the road surface: never coincident with it
    assert 5.0 < paint.mesh.area < 0.15 * roads.area  # thin dashes, not the whole road


def _footprint(obj):
    from shapely.geometry import Polygon

    tri = obj.mesh.vertices[obj.mesh.faces][:, :, :2] + obj.poses[0][:2, 3]
    return unary_union([Polygon(t) for t in tri if Polygon(t).area > 0])


def test_storey_height_follows_building_levels():
    from worldgen.generators.city.buildings import building_shape

    city = load_spec(SPECS / "city.toml").generator.city
    rng = np.random.default_rng(0)
    assert building_shape(box(0, 0, 20, 10), {"building": "yes", "building:levels": "5"}, city, rng).storey == 3.0
    tall = building_shape(
        box(0, 0, 20, 10), {"building": "yes", "building:levels": "4", "height": "14", "roof:shape": "flat"}, city, rng
    )
    assert tall.storey == 14 / 4
