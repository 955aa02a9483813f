"""The whole spec: its sections and the checks that span several of them."""

from __future__ import annotations

import hashlib

from pydantic import Field, model_validator

from .base import Strict, canonical_json
from .camera import CameraSpec
from .generators import GeneratorSpec
from .objects import ObjectSpec
from .render import LightSpec, OutputsSpec, RenderSpec
from .sensors import Sensors, check_rig

# Bounds on the plan (docs/FORMAT.md "Limits"): shard folders and file names carry 6-digit shard and scene and
# 4-digit frame numbers, and a manifest lists every sample (dataset.json describes the shard plan, format v3).
MAX_SCENES = 1_000_000
MAX_FRAMES = 10_000
MAX_SHARDS = 1_000_000  # = MAX_SCENES, so binding only if that is raised: shard folders are 6-digit numbers
MAX_SHARD_SAMPLES = 100_000


class DatasetSpec(Strict):
    name: str = Field(
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=200, description="dataset name (letters, digits, _ . -)"
    )
    seed: int = Field(ge=0, lt=2**63, description="master seed; scene i draws from (seed, i) alone")
    scenes: int = Field(ge=1, le=MAX_SCENES, description="number of scenes")
    frames: int = Field(ge=1, le=MAX_FRAMES, description="frames per scene")
    fps: float = Field(24.0, gt=0, le=1e6, description="frames per second of the recorded sequence")
    scenes_per_shard: int = Field(
        1, ge=1, le=MAX_SCENES, description="scenes written into one shard (the unit of resume)"
    )

    @model_validator(mode="after")
    def _check_plan(self):
        shards = -(-self.scenes // self.scenes_per_shard)
        if shards > MAX_SHARDS:
            raise ValueError(
                f"{self.scenes} scenes at scenes_per_shard = {self.scenes_per_shard} make {shards} "
                f"shards, more than {MAX_SHARDS}: raise scenes_per_shard"
            )
        return self


class Spec(Strict):
    dataset: DatasetSpec
    generator: GeneratorSpec
    objects: list[ObjectSpec] = []
    camera: CameraSpec = CameraSpec()
    light: LightSpec = LightSpec()
    render: RenderSpec = RenderSpec()
    outputs: OutputsSpec = OutputsSpec()
    sensors: Sensors = Field([], description="[[sensors]]: rig cameras, stereo pairs, ToF (worldgen.sensors)")

    @model_validator(mode="after")
    def _check(self):
        if not self.outputs.modalities():
            raise ValueError("outputs: every modality is switched off")
        cameras = max(1, sum(len(s.camera_names()) for s in self.sensors if s.kind != "tof"))
        samples = min(self.dataset.scenes_per_shard, self.dataset.scenes) * self.dataset.frames * cameras
        if samples > MAX_SHARD_SAMPLES:
            raise ValueError(
                f"dataset: a shard of {min(self.dataset.scenes_per_shard, self.dataset.scenes)} scenes x "
                f"{self.dataset.frames} frames x {cameras} cameras holds {samples} samples, more than "
                f"{MAX_SHARD_SAMPLES}: lower scenes_per_shard"
            )
        check_rig(getattr(self.camera, "model", "pinhole"), self.sensors)  # sensors that need a pinhole [camera]
        where, phys = self.generator.physics() or ("", None)
        if phys is not None:
            for what, seconds in (("1/fps", 1 / self.dataset.fps), ("warmup", phys.warmup)):
                steps = seconds / phys.timestep
                if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
                    raise ValueError(
                        f"{where}.timestep: {phys.timestep} s does not divide {what} = {seconds} s into whole steps"
                    )
        dynamic_objects = {o.name for o in self.objects if o.dynamic}
        for i, push in enumerate(phys.pushes if phys is not None else []):
            if isinstance(push.object, str) and push.object not in dynamic_objects:
                raise ValueError(f"{where}.pushes[{i}].object: {push.object!r} is not a dynamic [[objects]] entry")
            if isinstance(push.object, int) and push.object < 0:
                raise ValueError(f"{where}.pushes[{i}].object: index must be >= 0, got {push.object}")
            if isinstance(push.object, int) and self.generator.kind == "pile":
                count = self.generator.pile.count
                fewest = int(count.support()[0]) if hasattr(count, "support") else int(count)
                if push.object >= fewest:
                    raise ValueError(
                        f"{where}.pushes[{i}].object: index {push.object} but a scene may have only "
                        f"{fewest} dropped objects (generator.pile.count)"
                    )
            if isinstance(push.object, int) and self.generator.kind == "fragmentation" and push.object != 0:
                raise ValueError(
                    f"{where}.pushes[{i}].object: 0 (the target) or an [[objects]] name, got {push.object}"
                )
        if self.generator.kind == "city" and self.objects:
            raise ValueError(
                "objects: [[objects]] are not supported by generator 'city' (its scene comes from the map)"
            )
        names = [o.name for o in self.objects]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"objects: duplicate names {dupes}")
        return self

    def sha256(self) -> str:
        """Hash of the canonical JSON form: equal specs give equal hashes, whatever their TOML layout."""
        return hashlib.sha256(canonical_json(self.model_dump(mode="json")).encode()).hexdigest()
