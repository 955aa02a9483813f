"""[[objects]]: explicit extra objects and their materials."""

from __future__ import annotations

from pydantic import Field, model_validator

from ..randomness import Num
from .base import Strict, Unit, Vec3
from .physics import CollisionName


class MaterialSpec(Strict):
    color: tuple[Unit, Unit, Unit] = (0.8, 0.8, 0.8)
    roughness: Unit = 0.5
    metallic: Unit = 0.0
    texture: str | None = None


class ObjectSpec(Strict):
    name: str = Field(min_length=1)
    mesh: str = Field(description="primitive:NAME, pyvista:NAME or a mesh file path")
    position: Vec3 = (0.0, 0.0, 0.0)
    rotation: Vec3 = Field((0.0, 0.0, 0.0), description="XYZ Euler angles, degrees")
    scale: Num(gt=0.0) = 1.0
    material: MaterialSpec = MaterialSpec()
    dynamic: bool = False
    class_name: str | None = Field(None, description="semantic class; defaults to the asset's category")
    mass: Num(gt=0.0) | None = None
    collision: CollisionName | None = Field(
        None, description="default: the exact mesh for static objects, the physics table's shape for dynamic ones"
    )

    @model_validator(mode="after")
    def _check_collision(self):
        if self.dynamic and self.collision == "mesh":
            raise ValueError("collision 'mesh' (exact triangle mesh) is only for static objects")
        return self
