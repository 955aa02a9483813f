"""City pictures without a renderer: area surfaces that never coincide."""

from __future__ import annotations

from pathlib import Path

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
