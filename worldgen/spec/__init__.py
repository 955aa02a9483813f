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

from .base import SpecError, Strict, Vec3, Unit, canonical_json
from .physics import CollisionName, RegionSpec, WindField, DragField, VortexField, AttractorField, FieldSpec, SettleSpec, PushSpec, PathPoint, PusherSpec, PhysicsSpec
from .city import RoofShape, StreetView, DroneView, CityOrbitView, SatelliteView, CityCameraSpec, CitySpec
from .generators import PileSpec, ProjectileSpec, FractureSpec, FragmentationSpec, GeneratorSpec
from .tasks import HoleSpec, ExploreView, ApproachView, GapSpec, ForestSpec, ThrowSpec, DodgeSpec
from .objects import MaterialSpec, ObjectSpec
from .camera import StaticMotion, OrbitMotion, FlyThroughMotion, HoverMotion, Keyframe, KeyframeMotion, Motion, CameraModel, FovKeyframe, CameraSpec
from .render import LightSpec, SunKeyframe, CyclesLightingSpec, CyclesMaterialsSpec, CyclesSpec, RaycastSpec, RenderSpec, OutputsSpec
from .model import DatasetSpec, Spec
from .loading import format_validation_error, parse_override, apply_override, read_toml, validate_data, load_spec, check_spec_files, json_schema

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
    "check_spec_files",
    "json_schema",
]
