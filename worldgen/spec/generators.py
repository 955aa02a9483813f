"""[generator]: the kind and the table of each physics-driven generator."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..randomness import IntNum, Num
from .base import Strict, Unit, Vec3
from .city import CitySpec
from .physics import PhysicsSpec
from .tasks import DodgeSpec, ForestSpec, GapSpec


class PileSpec(Strict):
    count: IntNum(ge=0, le=500) = {"int": [4, 8]}  # 0: only the explicit [[objects]]
    assets: list[str] = Field(
        default=["primitive:cube", "primitive:sphere", "primitive:cylinder", "pyvista:ant"],
        min_length=1,
        description="asset sources: primitive:NAME, pyvista:NAME, library:FAMILY[:N], shapenet:ROOT[/SYNSET[/MODEL]], "
        "gso:ROOT[/NAME], list:PATH (asset list file) or a mesh path",
    )
    size: Num(gt=0.0) = {"uniform": [0.15, 0.35]}
    drop_height: Num(ge=0.0) = {"uniform": [0.4, 1.5]}
    spread: Num(ge=0.0) = 0.5
    ground_size: float = Field(8.0, gt=0)
    ground_color: tuple[Unit, Unit, Unit] = (0.45, 0.42, 0.38)
    physics: PhysicsSpec = PhysicsSpec()


class ProjectileSpec(Strict):
    """A rigid body shot at the target: it starts at ``start`` moving at ``speed`` towards the aim point."""

    mesh: str = "primitive:sphere"
    size: Num(gt=0.0) = 0.02  # longest extent, metres
    mass: Num(gt=0.0) = 0.01  # kg
    speed: Num(gt=0.0) = 15.0  # m/s
    start: Vec3 = (-0.5, 0.0, 0.05)  # metres, world
    aim: Vec3 = Field((0.0, 0.0, 0.0), description="aim point, metres from the target's centre of mass")
    collision: Literal["sphere", "convex_hull", "box"] = "sphere"
    color: tuple[Unit, Unit, Unit] = (0.7, 0.6, 0.3)


class FractureSpec(Strict):
    pieces: IntNum(ge=1, le=200) = {"int": [8, 16]}  # Voronoi cells (a cell cut in two gives two pieces)
    seeds: Literal["uniform", "impact"] = Field(
        "impact", description="seed points: uniform in the solid, or clustered around the impact point"
    )
    spread: Num(gt=0.0) = 0.3  # impact seeds: Gaussian sigma as a fraction of the target's size
    trigger: Literal["impact", "field"] = Field(
        "impact",
        description="break on the projectile's contact, or when the field force on the target exceeds threshold",
    )
    threshold: Num(ge=0.0) = 0.0  # impact: contact impulse, N s; field: force, N


class FragmentationSpec(Strict):
    targets: list[str] = Field(["library:mug"], min_length=1, description="asset sources of the object that breaks")
    size: Num(gt=0.0) = 0.12  # longest extent of the target, metres
    position: tuple[Num(), Num()] = (0.0, 0.0)  # x, y on the ground, metres
    yaw: Num() = {"uniform": [0.0, 360.0]}  # degrees about z
    class_name: str | None = Field(None, description="semantic class of the target; default: its asset's")
    fracture: FractureSpec = FractureSpec()
    projectile: ProjectileSpec | None = Field(
        None, description="the body shot at the target; default: a ProjectileSpec() when fracture.trigger = 'impact'"
    )
    ground_size: float = Field(4.0, gt=0)
    ground_color: tuple[Unit, Unit, Unit] = (0.45, 0.42, 0.38)
    physics: PhysicsSpec = PhysicsSpec()

    @model_validator(mode="after")
    def _check(self):
        if self.fracture.trigger == "field" and not self.physics.fields:
            raise ValueError("fracture.trigger = 'field' needs at least one [[generator.fragmentation.physics.fields]]")
        return self

    def shot(self) -> ProjectileSpec | None:
        """The projectile, if there is one (an impact trigger always has one)."""
        if self.projectile is None and self.fracture.trigger == "impact":
            return ProjectileSpec()
        return self.projectile


class GeneratorSpec(Strict):
    kind: Literal["pile", "city", "fragmentation", "gap", "forest", "dodge"]
    pile: PileSpec = PileSpec()
    city: CitySpec | None = None
    fragmentation: FragmentationSpec | None = None
    gap: GapSpec | None = None
    forest: ForestSpec | None = None
    dodge: DodgeSpec | None = None

    @model_validator(mode="after")
    def _check_city(self):
        if self.kind == "city" and self.city is None:
            raise ValueError("generator.kind = 'city' needs a [generator.city] table with osm = FILE")
        if self.kind != "city" and self.city is not None:
            raise ValueError(f"[generator.city] is given but generator.kind is {self.kind!r}")
        if self.kind != "fragmentation" and self.fragmentation is not None:
            raise ValueError(f"[generator.fragmentation] is given but generator.kind is {self.kind!r}")
        for task in ("gap", "forest", "dodge"):
            if self.kind != task and getattr(self, task) is not None:
                raise ValueError(f"[generator.{task}] is given but generator.kind is {self.kind!r}")
        return self

    def task(self):
        """The task table of a gap / forest / dodge generator (its defaults when the table is absent), else None."""
        defaults = {"gap": GapSpec, "forest": ForestSpec, "dodge": DodgeSpec}
        if self.kind not in defaults:
            return None
        return getattr(self, self.kind) or defaults[self.kind]()

    def physics(self) -> tuple[str, PhysicsSpec] | None:
        """(key path, physics table) of the generator that simulates, or None."""
        if self.kind == "pile":
            return "generator.pile.physics", self.pile.physics
        if self.kind == "fragmentation":
            return "generator.fragmentation.physics", (self.fragmentation or FragmentationSpec()).physics
        return None
