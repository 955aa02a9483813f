"""Buildings: every closed ``building=*`` way and building multipolygon relation becomes a solid.

Heights follow OSM's conventions: ``height`` is the total height to the top of the roof;
``building:levels`` counts the storeys below the roof (walls = levels x level height, a pitched
roof rises above that); otherwise the wall height is drawn from the spec. ``roof:height`` and
``roof:angle`` set the roof's rise; ``roof:shape`` picks the shape (other OSM shapes map to the
nearest of the four built ones, see ROOF_ALIASES), else it is drawn from the spec's weights.
Each building draws from its own random stream keyed by its OSM id, so a building looks the same
whichever other buildings the crop or the camera keeps.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
import shapely
import trimesh

from ...randomness import draw
from ...spec import CitySpec
from .polygons import slab_mesh
from .roofs import FLAT_ROOF_THICKNESS, pitched_height, roof_mesh

ROOF_ALIASES = {
    "flat": "flat",
    "gabled": "gabled",
    "hipped": "hipped",
    "pyramidal": "pyramidal",
    "half-hipped": "hipped",
    "mansard": "hipped",
    "gambrel": "gabled",
    "saltbox": "gabled",
    "skillion": "gabled",
    "round": "gabled",
    "dome": "pyramidal",
    "onion": "pyramidal",
    "cone": "pyramidal",
    "side_hipped": "hipped",
}
MIN_WALL = 2.0  # m: walls are never lower than this
_FEET = 0.3048


def is_building(tags: dict) -> bool:
    return "building" in tags and tags["building"] != "no"


def parse_length(text: str | None) -> float | None:
    """Metres from an OSM length tag ('12', '12.5 m', '12,5', "40'", '40 ft'); None if not a length."""
    if text is None:
        return None
    m = re.fullmatch(r"\s*([0-9]+(?:[.,][0-9]+)?)\s*(m|metres|meters|ft|feet|')?\s*", text)
    if not m:
        return None
    value = float(m.group(1).replace(",", "."))
    return value * _FEET if m.group(2) in ("ft", "feet", "'") else value


def parse_number(text: str | None) -> float | None:
    try:
        value = float(str(text).replace(",", "."))
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class BuildingShape:
    """Where the walls end and what sits on them."""

    eaves: float  # wall height, m (the top of a flat roof)
    roof_shape: str
    ridge: float  # rise of a pitched roof above the eaves, m (0 for flat)
    across: bool
    source: str  # "height", "levels" or "spec": where the height came from
    storey: float = 3.0  # metres per storey: eaves / building:levels where tagged (window rows of the facade)

    @property
    def top(self) -> float:
        return self.eaves + self.ridge


def building_shape(poly, tags: dict, city: CitySpec, rng: np.random.Generator) -> BuildingShape:
    """Eaves, roof shape and ridge of one building from its tags, with the spec filling the gaps."""
    weights = np.asarray(city.roof_weights, dtype=np.float64)
    drawn_shape = city.roof_shapes[int(rng.choice(len(weights), p=weights / weights.sum()))]
    shape = ROOF_ALIASES.get(str(tags.get("roof:shape", "")).strip().lower(), drawn_shape)
    across = tags.get("roof:orientation") == "across"
    pitch = parse_number(tags.get("roof:angle"))
    pitch = pitch if pitch is not None and 0 < pitch < 80 else draw(city.roof_pitch, rng)
    ridge = 0.0 if shape == "flat" else pitched_height(poly, pitch, across)
    roof_height = parse_length(tags.get("roof:height"))
    if shape != "flat" and roof_height is not None:
        ridge = roof_height
    level_height = draw(city.level_height, rng)
    spec_height = draw(city.default_height, rng)
    height = parse_length(tags.get("height"))
    levels = parse_number(tags.get("building:levels"))
    if height is not None and height > 0:
        ridge = min(ridge, 0.5 * height)  # never more roof than half the building
        storey = (height - ridge) / max(round(levels), 1) if levels is not None and levels > 0 else level_height
        return BuildingShape(height - ridge, shape, ridge, across, "height", storey)
    if levels is not None and levels > 0:
        return BuildingShape(levels * level_height, shape, ridge, across, "levels", level_height)
    return BuildingShape(max(spec_height, MIN_WALL), shape, ridge, across, "spec", level_height)


def building_meshes(poly, shape: BuildingShape, origin) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """(walls, roof) meshes, vertices relative to ``origin`` (x, y)."""
    wall_top = shape.eaves - FLAT_ROOF_THICKNESS if shape.roof_shape == "flat" else shape.eaves
    wall_top = max(wall_top, 0.05)
    walls = slab_mesh(poly, 0.0, wall_top, origin)
    roof = (
        roof_mesh(poly, shape.eaves, shape.roof_shape, shape.ridge, shape.across, origin)
        if shape.roof_shape != "flat"
        else slab_mesh(poly, wall_top, shape.eaves, origin)
    )
    return walls, roof


CLUTTER_KINDS = ("ac_unit", "chimney", "antenna")


def clutter_mesh(kind: str, rng: np.random.Generator) -> trimesh.Trimesh:
    """One rooftop item standing on z = 0 at the origin."""
    if kind == "ac_unit":
        m = trimesh.creation.box(extents=(rng.uniform(0.8, 1.6), rng.uniform(0.6, 1.0), rng.uniform(0.5, 1.0)))
    elif kind == "chimney":
        m = trimesh.creation.box(extents=(rng.uniform(0.4, 0.7), rng.uniform(0.4, 0.7), rng.uniform(0.8, 1.8)))
    else:
        h = rng.uniform(1.5, 4.0)
        mast = trimesh.creation.cylinder(radius=0.04, height=h, sections=6)
        mast.apply_translation((0, 0, h / 2))
        dish = trimesh.creation.cylinder(radius=0.3, height=0.05, sections=10)
        dish.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, (0, 1, 0)))
        dish.apply_translation((0.1, 0, 0.7 * h))
        return trimesh.util.concatenate([mast, dish])
    m.apply_translation((0, 0, m.extents[2] / 2))
    return m


def sample_in(poly, count: int, rng: np.random.Generator) -> np.ndarray:
    """(<= count, 2) points uniform in ``poly`` by rejection from its bounding box."""
    if count <= 0 or poly.is_empty or poly.area <= 0:
        return np.zeros((0, 2))
    x0, y0, x1, y1 = poly.bounds
    fill = poly.area / max((x1 - x0) * (y1 - y0), 1e-12)
    out = []
    have = 0
    for _ in range(20):
        n = int(math.ceil((count - have) / max(fill, 1e-3) * 1.2)) + 4
        pts = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
        pts = pts[shapely.contains_xy(poly, pts[:, 0], pts[:, 1])]
        out.append(pts)
        have += len(pts)
        if have >= count:
            break
    return np.concatenate(out)[:count]
