"""The physics table shared by the simulated generators (pile, fragmentation)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from ..randomness import Num
from .base import Strict, Unit, Vec3

CollisionName = Literal["convex_hull", "convex_decomposition", "mesh", "box", "sphere", "cylinder"]


class RegionSpec(Strict):
    """Where a force field acts (on bodies whose centre of mass is inside)."""

    shape: Literal["everywhere", "sphere", "box"] = "everywhere"
    centre: Vec3 = (0.0, 0.0, 0.0)  # sphere
    radius: Num(gt=0.0) = 1.0  # sphere, metres
    low: Vec3 = (-1.0, -1.0, -1.0)  # box corners, metres
    high: Vec3 = (1.0, 1.0, 1.0)


class _FieldBase(Strict):
    keys: list[tuple[float, float]] | None = Field(
        None,
        min_length=1,
        description="[[t, factor], ...]: strength x factor, piecewise linear in seconds since "
        "frame 0 (held outside; before frame 0 the first factor)",
    )
    region: RegionSpec = RegionSpec()

    @model_validator(mode="after")
    def _keys_increasing(self):
        times = [t for t, _ in self.keys or []]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"keys times must be strictly increasing, got {times}")
        return self


class WindField(_FieldBase):
    type: Literal["wind"]
    direction: Vec3 = (1.0, 0.0, 0.0)
    strength: Num(ge=0.0) = 5.0  # wind speed, m/s; quadratic drag on the body's velocity relative to the air
    turbulence: Num(ge=0.0) = 0.0  # gust amplitude, fraction of the speed
    turbulence_scale: float = Field(1.0, gt=0, description="gust size, metres")
    turbulence_period: float = Field(1.0, gt=0, description="gust period, seconds")
    drag_coefficient: Num(gt=0.0) = 1.0


class DragField(_FieldBase):
    type: Literal["drag"]
    strength: Num(ge=0.0) = 0.1  # N s/m: F = -strength * v


class VortexField(_FieldBase):
    type: Literal["vortex"]
    centre: Vec3 = (0.0, 0.0, 0.0)
    axis: Vec3 = (0.0, 0.0, 1.0)
    strength: Num() = 2.0  # tangential acceleration, m/s^2, right-handed about axis
    inflow: Num() = 0.0  # acceleration towards the axis, as a fraction of strength


class AttractorField(_FieldBase):
    type: Literal["attractor"]
    centre: Vec3 = (0.0, 0.0, 0.0)
    strength: Num() = 1.0  # m/s^2 towards centre (at 1 m for inverse_square); negative repels
    falloff: Literal["constant", "inverse_square"] = "constant"
    min_distance: float = Field(0.05, gt=0, description="inverse_square: acceleration capped at this distance")


FieldSpec = Annotated[WindField | DragField | VortexField | AttractorField, Field(discriminator="type")]


class SettleSpec(Strict):
    speed: float = Field(0.02, gt=0, description="m/s: a body is calm below this speed ...")
    angular_speed: float = Field(0.2, gt=0, description="... and this angular speed, rad/s")
    hold: float = Field(0.2, gt=0, description="seconds every body must stay calm")
    timeout: float = Field(10.0, gt=0, description="seconds after warmup; recording then starts anyway")


class PushSpec(Strict):
    """At frame ``frame`` (right after it is recorded) push an object with an impulse at a point."""

    frame: int = Field(ge=0)
    object: int | str = Field(description="index of a dropped object (0 = first) or the name of an [[objects]] entry")
    impulse: Vec3 = Field(description="N s, world frame")
    point: Vec3 = Field((0.0, 0.0, 0.0), description="metres, in the object's frame (origin = centre of mass)")


class PathPoint(Strict):
    frame: float = Field(ge=0, description="frame number (fractions allowed); linear in time in between")
    position: Vec3


class PusherSpec(Strict):
    """A kinematic body moving along a path: it pushes whatever is in its way and is not pushed back."""

    shape: Literal["box", "sphere", "cylinder"] = "box"
    size: Vec3 = (0.1, 0.1, 0.1)  # extents, metres (sphere: the first is the diameter)
    path: list[PathPoint] = Field(min_length=1)
    friction: Num(ge=0.0) = 0.5
    mass: float = Field(1000.0, gt=0, description="kg: how hard contacts are resolved against it")
    color: tuple[Unit, Unit, Unit] = (0.2, 0.2, 0.25)

    @model_validator(mode="after")
    def _increasing(self):
        frames = [p.frame for p in self.path]
        if any(b <= a for a, b in zip(frames, frames[1:])):
            raise ValueError(f"path frames must be strictly increasing, got {frames}")
        return self


class PhysicsSpec(Strict):
    gravity: float = Field(-9.81, description="acceleration along world z, m/s^2")
    timestep: float = Field(1 / 240, gt=0, le=0.1, description="Bullet step, s; must divide 1/fps")
    substeps: int = Field(1, ge=1, le=100)
    warmup: float = Field(0.0, ge=0, description="seconds simulated before the first recorded frame")
    friction: Num(ge=0.0) = 0.5
    restitution: Unit = 0.2
    density: Num(gt=0.0) = 500.0  # kg/m^3; mass = density x the mesh's volume (its convex hull's when the mesh is open)
    mass: Num(gt=0.0) | None = Field(None, description="kg per dynamic object; replaces density when given")
    rolling_friction: Num(ge=0.0) = 0.0
    linear_damping: Num(ge=0.0, le=1.0) = 0.0
    angular_damping: Num(ge=0.0, le=1.0) = 0.04
    collision: CollisionName = Field("convex_hull", description="collision shape of dynamic objects")
    collision_by_class: dict[str, CollisionName] = Field(
        {}, description="per semantic class, e.g. { mug = 'convex_decomposition' }"
    )
    collision_margin: Num(ge=0.0) | None = Field(None, description="metres; default: Bullet's per shape")
    fields: list[FieldSpec] = Field([], description="[[...physics.fields]] with type = wind/drag/vortex/attractor")
    record: Literal["warmup", "settled"] = Field(
        "warmup", description="'settled': frame 0 is the first step after warmup at which everything has settled"
    )
    settle: SettleSpec = SettleSpec()
    pushes: list[PushSpec] = []
    pushers: list[PusherSpec] = []

    @model_validator(mode="after")
    def _check_collision(self):
        if self.collision == "mesh" or "mesh" in self.collision_by_class.values():
            raise ValueError("collision 'mesh' (exact triangle mesh) is only for static [[objects]]")
        return self
