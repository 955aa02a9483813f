"""The declarative scene spec: TOML in, validated typed models out.

Every table rejects unknown keys; every error becomes one :class:`SpecError` line naming the
key path (``camera.orbit.radius``) or, for TOML syntax errors, the file, line and column.
A table that selects a variant (``generator.kind``, ``camera.motion``) takes that variant's
parameters from the sub-table of the same name (``[generator.pile]``, ``[camera.orbit]``).

One module per part of the spec: ``base`` (strict model, units, the error), ``physics``,
``generators`` and ``city``, ``objects``, ``camera``, ``render`` ([light], [render], [outputs]),
``model`` (the whole :class:`Spec`) and ``loading`` (TOML, --set overrides, file checks, schema).
"""

from __future__ import annotations

from .base import SpecError, Strict, Unit, Vec3, canonical_json
from .camera import (
    CameraModel,
    CameraSpec,
    FlyThroughMotion,
    FovKeyframe,
    HoverMotion,
    Keyframe,
    KeyframeMotion,
    Motion,
    OrbitMotion,
    StaticMotion,
)
from .city import CityCameraSpec, CityOrbitView, CitySpec, DroneView, RoofShape, SatelliteView, StreetView
from .generators import FractureSpec, FragmentationSpec, GeneratorSpec, PileSpec, ProjectileSpec
from .loading import (
    apply_override,
    format_validation_error,
    json_schema,
    load_spec,
    parse_override,
    read_toml,
    validate_data,
)
from .model import DatasetSpec, Spec
from .objects import MaterialSpec, ObjectSpec
from .physics import (
    AttractorField,
    CollisionName,
    DragField,
    FieldSpec,
    PathPoint,
    PhysicsSpec,
    PusherSpec,
    PushSpec,
    RegionSpec,
    SettleSpec,
    VortexField,
    WindField,
)
from .render import (
    CyclesLightingSpec,
    CyclesMaterialsSpec,
    CyclesSpec,
    LightSpec,
    OutputsSpec,
    RaycastSpec,
    RenderSpec,
    SunKeyframe,
)
from .tasks import ApproachView, DodgeSpec, ExploreView, ForestSpec, GapSpec, HoleSpec, ThrowSpec

__all__ = [
    "SpecError",
    "Strict",
    "Vec3",
    "Unit",
    "canonical_json",
    "CollisionName",
    "RegionSpec",
    "WindField",
    "DragField",
    "VortexField",
    "AttractorField",
    "FieldSpec",
    "SettleSpec",
    "PushSpec",
    "PathPoint",
    "PusherSpec",
    "PhysicsSpec",
    "RoofShape",
    "StreetView",
    "DroneView",
    "CityOrbitView",
    "SatelliteView",
    "CityCameraSpec",
    "CitySpec",
    "PileSpec",
    "ProjectileSpec",
    "FractureSpec",
    "FragmentationSpec",
    "GeneratorSpec",
    "HoleSpec",
    "ExploreView",
    "ApproachView",
    "GapSpec",
    "ForestSpec",
    "ThrowSpec",
    "DodgeSpec",
    "MaterialSpec",
    "ObjectSpec",
    "StaticMotion",
    "OrbitMotion",
    "FlyThroughMotion",
    "HoverMotion",
    "Keyframe",
    "KeyframeMotion",
    "Motion",
    "CameraModel",
    "FovKeyframe",
    "CameraSpec",
    "LightSpec",
    "SunKeyframe",
    "CyclesLightingSpec",
    "CyclesMaterialsSpec",
    "CyclesSpec",
    "RaycastSpec",
    "RenderSpec",
    "OutputsSpec",
    "DatasetSpec",
    "Spec",
    "format_validation_error",
    "parse_override",
    "apply_override",
    "read_toml",
    "validate_data",
    "load_spec",
    "json_schema",
]
