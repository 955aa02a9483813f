"""The task generators' tables: [generator.gap], [generator.forest], [generator.dodge] (thesis ch. 2.3, 5.3).

Distances are metres, angles degrees, speeds m/s; every number may be a distribution. The
defaults are the thesis's set-ups (docs/FORMAT.md "Task scenes").
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..randomness import IntNum, Num
from .base import Strict, Unit, Vec3


def _bounds(value) -> tuple[float, float]:
    """(lowest, highest) value a number or distribution can take."""
    return value.support() if hasattr(value, "support") else (value, value)


HoleShape = Literal["random", "star", "superellipse", "egg", "infinity", "rectangle", "cartoon", "polygon", "mask"]
# Offline photos the walls can wear: scikit-image's bundled images, the Cycles renderer's photo source.
WallTexture = Literal["brick", "grass", "gravel", "coffee", "chelsea", "astronaut", "rocket", "hubble_deep_field"]


class HoleSpec(Strict):
    """One hole in the foreground wall; ``position`` is its centre on the wall (x right, z up from the
    wall's centre), None: placed at random where it overlaps no other hole. ``random`` draws one of the
    generated shapes (star, superellipse, egg, infinity, rectangle, cartoon) per scene."""

    shape: HoleShape = "star"
    size: Num(gt=0.0) = {"uniform": [0.5, 0.9]}  # longest extent, metres
    rotation: Num() = {"uniform": [0.0, 360.0]}  # degrees in the wall plane
    position: tuple[Num(), Num()] | None = None
    vertices: IntNum(ge=3, le=64) = {"int": [5, 12]}  # star: corners
    roughness: Num(ge=0.0, le=0.9) = 0.4  # star: relative radius variation
    exponent: Num(gt=0.0) = {"uniform": [0.6, 4.0]}  # superellipse: |x/a|^n + |y/b|^n = 1
    aspect: Num(gt=0.0, le=1.0) = {"uniform": [0.5, 1.0]}  # superellipse, rectangle, egg: short / long side
    points: list[tuple[float, float]] | None = Field(
        None, description="polygon: the outline, metres in the wall plane (scaled to size when size is given)"
    )
    mask: str | None = Field(None, description="mask: an image file whose largest bright region is the hole")

    @model_validator(mode="after")
    def _check(self):
        if self.shape == "polygon" and (self.points is None or len(self.points) < 3):
            raise ValueError("shape = 'polygon' needs points = [[x, y], ...] with at least 3 points")
        if self.shape == "mask" and self.mask is None:
            raise ValueError("shape = 'mask' needs mask = IMAGE")
        if self.points is not None and self.shape != "polygon":
            raise ValueError(f"points is for shape = 'polygon', not {self.shape!r}")
        if self.mask is not None and self.shape != "mask":
            raise ValueError(f"mask is for shape = 'mask', not {self.shape!r}")
        if self.points is not None:
            import shapely
            from shapely.geometry import Polygon

            poly = Polygon(self.points)
            if not poly.is_valid or poly.area <= 0:
                raise ValueError(f"points: not a simple polygon ({shapely.is_valid_reason(poly)})")
        return self


class ExploreView(Strict):
    """GapFlyt/Ajna's exploratory motion: small diagonal (or random-direction) translations facing the wall."""

    pattern: Literal["diagonal", "random"] = "diagonal"
    amplitude: Num(gt=0.0) = 0.15  # metres of travel from the start pose
    start_jitter: Num(ge=0.0) = 0.2  # metres, uniform offset of the start in x and z


class ApproachView(Strict):
    """A straight flight from the start pose through the safest point (centre of the widest hole's circle)."""

    speed: Num(gt=0.0) = 1.0  # m/s
    start_jitter: Num(ge=0.0) = 0.2


class GapSpec(Strict):
    holes: list[HoleSpec] = Field([HoleSpec()], min_length=1, max_length=16)
    foreground_distance: Num(gt=0.0) = 3.0  # start pose to the foreground wall's front face
    background_distance: Num(gt=0.0) = 7.2  # start pose to the background wall
    wall_size: tuple[Num(gt=0.0), Num(gt=0.0)] = (6.0, 4.0)  # foreground wall width, height
    wall_thickness: float = Field(0.02, gt=0, description="metres; the wall is near-planar")
    camera_height: Num(gt=0.0) = 1.5  # start pose height; the wall's centre is at this height too
    textures: Literal["same", "different", "none"] = Field(
        "different", description="one photo on both walls, a different photo each, or plain colours (hard parallax)"
    )
    texture_choices: list[WallTexture] = Field(["brick", "gravel", "grass", "coffee", "chelsea"], min_length=1)
    texture_tile: Num(gt=0.0) = 1.5  # metres one copy of the photo covers
    robot_radius: float = Field(0.1, gt=0, description="metres; free_mask and clearance are for this radius")
    min_clearance: float | None = Field(
        0.08,
        ge=0,
        description="holes are scaled up until their inscribed circle exceeds robot_radius by this "
        "(thesis: 8 cm); None keeps the drawn sizes",
    )
    camera: Literal["explore", "approach", "spec"] = "explore"
    explore: ExploreView = ExploreView()
    approach: ApproachView = ApproachView()

    @model_validator(mode="after")
    def _check(self):
        fg, bg = _bounds(self.foreground_distance)[1], _bounds(self.background_distance)[0]
        if bg <= fg + self.wall_thickness:
            raise ValueError(f"background_distance ({bg}) must exceed foreground_distance ({fg}) + wall_thickness")
        return self


class ForestSpec(Strict):
    obstacles: Literal["cylinders", "boxes", "trees"] = "cylinders"
    area: tuple[float, float] = Field((7.0, 5.0), description="x (start to goal) by y extent of the field, metres")
    density: Num(ge=0.0) = 0.5  # obstacles per m^2 of the area
    min_spacing: Num(ge=0.0) = 0.3  # metres between obstacle footprints
    cylinder_diameter: Num(gt=0.0) = 0.48  # thesis: play tunnels
    cylinder_height: Num(gt=0.0) = 1.83
    box_size: list[tuple[Num(gt=0.0), Num(gt=0.0), Num(gt=0.0)]] = Field(
        [(0.6, 0.6, 0.6), (1.37, 0.6, 0.2)], min_length=1, description="box extents drawn from (cubes, mats), metres"
    )
    tree_height: Num(gt=0.0) = {"uniform": [3.0, 7.0]}
    trunk_radius: Num(gt=0.0) = {"uniform": [0.08, 0.2]}
    crown_radius: Num(gt=0.0) = {"uniform": [0.6, 1.4]}
    ground_relief: Num(ge=0.0) = 0.15  # trees: amplitude of the uneven ground, metres (flat for the others)
    solvable: bool = Field(True, description="keep a collision-free corridor from start to goal for robot_radius")
    robot_radius: float = Field(0.2, gt=0)
    corridor_waypoints: IntNum(ge=0, le=16) = 2  # random bends of the guaranteed corridor
    flight_height: Num(gt=0.0) = 1.0  # start, goal and the corridor camera's height above z = 0
    free_distance: float = Field(3.0, gt=0, description="free_mask: no obstacle within this range along the ray")
    neighbourhood: float = Field(
        0.25,
        gt=0,
        le=1,
        description="safe point: half-size of the window N around the goal direction, fraction of the image width",
    )
    camera: Literal["corridor", "spec"] = Field(
        "corridor", description="fly along the guaranteed corridor (needs solvable) or use [camera]"
    )
    speed: Num(gt=0.0) = 3.2  # corridor camera, m/s (thesis: 3.2 m/s average)
    ground_color: tuple[Unit, Unit, Unit] = (0.35, 0.32, 0.25)

    @model_validator(mode="after")
    def _check(self):
        if self.camera == "corridor" and not self.solvable:
            raise ValueError("camera = 'corridor' needs solvable = true (it flies the guaranteed corridor)")
        if not all(a > 0 for a in self.area):
            raise ValueError(f"area must be two positive lengths, got {list(self.area)}")
        return self


ThrownName = Literal["ball", "car", "airplane", "quadrotor"]


class ThrowSpec(Strict):
    """One object thrown (parabolic, under gravity) or flown (linear) at the hovering camera."""

    object: str = Field(
        "ball",
        description="ball (140 mm), car (185x95x45 mm), airplane (270x250x160 mm), "
        "quadrotor (440x370x160 mm) or any asset source",
    )
    size: Num(gt=0.0) | None = Field(None, description="longest extent for an asset source, metres")
    trajectory: Literal["auto", "parabolic", "linear"] = Field(
        "auto", description="auto: linear for the quadrotor (it flies), parabolic for the rest"
    )
    speed: Num(gt=0.0) = {"uniform": [4.5, 8.0]}  # launch speed
    distance: Num(gt=0.0) = {"uniform": [4.8, 6.0]}  # launch point to the hover position
    azimuth: Num(ge=-180.0, le=180.0) = {"uniform": [-35.0, 35.0]}  # launch direction off the optical axis
    elevation: Num(ge=-60.0, le=80.0) = {"uniform": [-5.0, 20.0]}  # of the launch point seen from the camera
    launch_time: Num(ge=0.0) = 0.1  # seconds after frame 0


class DodgeSpec(Strict):
    throws: list[ThrowSpec] = Field([ThrowSpec()], min_length=1, max_length=16)
    hover_position: Vec3 = (0.0, 0.0, 1.5)
    look_at: Vec3 = (0.0, 5.0, 1.5)
    jitter: Num(ge=0.0) = 0.01  # hover position noise, metres (sigma)
    look_jitter: Num(ge=0.0) = 0.01
    jitter_time: float = Field(
        0.0,
        ge=0,
        description="seconds: correlation time of the hover noise (an Ornstein-Uhlenbeck drift of the same sigma); "
        "0: independent per frame",
    )
    body_radius: float = Field(0.15, gt=0, description="metres: a throw hits when it passes this close")
    gravity: float = Field(9.81, ge=0)
    timestep: float = Field(1 / 480, gt=0, description="longest Bullet step, seconds (shortened to divide 1/fps)")
    ground_size: float = Field(30.0, gt=0)
    ground_color: tuple[Unit, Unit, Unit] = (0.4, 0.42, 0.38)
    backdrop: bool = Field(True, description="a textured wall behind the launch points")
