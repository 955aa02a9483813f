"""[light], [render] (with [render.cycles]) and [outputs]."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_serializer, model_validator

from ..randomness import Num
from .base import Strict, Unit


class LightSpec(Strict):
    elevation: Num(ge=-90.0, le=90.0) = {"uniform": [35.0, 70.0]}  # sun elevation, degrees
    azimuth: Num() = {"uniform": [0.0, 360.0]}  # degrees, counter-clockwise from +x
    power: Num(ge=0.0) = 3.0
    color: tuple[Unit, Unit, Unit] = (1.0, 0.97, 0.92)


class SunKeyframe(Strict):
    frame: int = Field(ge=0)
    elevation: float | None = Field(None, ge=-90, le=90, description="degrees")
    azimuth: float | None = Field(None, description="degrees, counter-clockwise from +x")
    power: float | None = Field(None, ge=0, description="W/m^2")
    temperature: float | None = Field(None, ge=800, le=20000, description="colour temperature, kelvin")


class CyclesLightingSpec(Strict):
    preset: Literal["scene", "midday", "sunset", "night"] = Field(
        "scene", description="scene: the [light] sun as drawn; otherwise the preset's elevation, power, colour"
    )
    weather: Literal["clear", "cloudy", "fog", "rain"] = "clear"
    sky: Literal["color", "sky_texture", "hdri"] = Field("color", description="color: render.background")
    hdri: str | None = Field(None, description="equirectangular HDR/EXR image file (sky = 'hdri')")
    hdri_strength: float = Field(1.0, ge=0)
    fog_density: float | None = Field(
        None,
        gt=0,
        description="fog extinction, 1/m; default: 1 / the median "
        "camera-to-object distance, so fog looks alike at every scene scale",
    )
    rain_drops: int = Field(300, ge=1, le=100000)
    sun_keyframes: list[SunKeyframe] = []

    @model_validator(mode="after")
    def _check(self):
        if (self.sky == "hdri") != (self.hdri is not None):
            raise ValueError("sky = 'hdri' and hdri = FILE go together")
        frames = [k.frame for k in self.sun_keyframes]
        if any(b <= a for a, b in zip(frames, frames[1:])):
            raise ValueError(f"sun_keyframes frames must be strictly increasing, got {frames}")
        return self


class CyclesMaterialsSpec(Strict):
    procedural: float = Field(0.0, ge=0, le=1, description="probability of a procedural texture per object")
    photo: float = Field(0.0, ge=0, le=1, description="probability of a photo warped onto an object")
    photo_folder: str | None = Field(None, description="folder of images; default: scikit-image's bundled photos")
    displacement: tuple[float, float] = Field((0.0, 0.0), description="range of relief (bump) distance, metres")
    normal_strength: tuple[float, float] = Field((0.0, 0.0), description="range of normal-map strength, 0..1")
    noise_sigma: float = Field(0.0, ge=0, description="std of the white Gaussian noise added to the height map")
    map_size: int = Field(64, ge=4, le=4096)

    @model_validator(mode="after")
    def _check(self):
        if self.procedural + self.photo > 1.0:
            raise ValueError(f"procedural + photo must be <= 1, got {self.procedural + self.photo}")
        for name in ("displacement", "normal_strength"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"{name} must be [lo, hi] with 0 <= lo <= hi, got {[lo, hi]}")
        return self


class CyclesSpec(Strict):
    samples: int = Field(16, ge=1, le=1 << 16)
    adaptive_threshold: float = Field(0.0, ge=0, le=1, description="adaptive sampling noise threshold; 0 = off")
    denoiser: Literal["none", "openimagedenoise", "optix"] = "openimagedenoise"
    device: Literal["cpu", "cuda", "optix"] = "cpu"
    fast_gi: bool = Field(False, description="Cycles' fast GI approximation instead of full global illumination")
    max_bounces: int = Field(8, ge=0, le=1024)
    filter_width: float = Field(
        0.01,
        ge=0.01,
        le=10,
        description="pixel filter (Blackman-Harris) width, pixels; 0.01 renders GT "
        "passes at pixel centres in the same render, wider anti-aliases RGB and adds a "
        "one-sample GT render",
    )
    seed: int = Field(0, ge=0, lt=2**31, description="mixed with the scene seed into Cycles' sampling seed")
    motion_blur: float = Field(0.0, ge=0, le=1, description="shutter in frames; 0 = off")
    threads: int = Field(0, ge=0, description="render threads; 0 = all cores")
    lighting: CyclesLightingSpec = CyclesLightingSpec()
    materials: CyclesMaterialsSpec = CyclesMaterialsSpec()

    @model_validator(mode="after")
    def _check(self):
        if self.denoiser == "optix" and self.device == "cpu":
            raise ValueError("denoiser = 'optix' needs an NVIDIA device (device = 'cuda' or 'optix')")
        return self


class RaycastSpec(Strict):
    textures: Literal["none", "uv", "all"] = Field(
        "none",
        description="preview RGB albedo: none = flat base colours; uv = the materials' images at their UVs; "
        "all = uv, and solid noise on every other object (worldgen/renderers/texture.py)",
    )


class RenderSpec(Strict):
    renderer: Literal["raycast", "cycles"] = "raycast"
    background: tuple[Unit, Unit, Unit] = (0.05, 0.05, 0.08)
    cycles: CyclesSpec = CyclesSpec()
    raycast: RaycastSpec = RaycastSpec()

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        """Leave [render.raycast] out while it holds its defaults, so specs written before it existed keep
        their dataset.json and spec_sha256 byte for byte."""
        out = handler(self)
        if self.raycast == RaycastSpec():
            out.pop("raycast", None)
        return out


class OutputsSpec(Strict):
    rgb: bool = True
    depth: bool = True
    normals: bool = True
    instance: bool = True
    semantic: bool = True
    flow_fw: bool = True
    flow_bw: bool = True
    boundary: bool = True
    boundary_depth_jump: float = Field(0.05, gt=0, description="relative depth step that marks a boundary")
    compression: Literal["none", "rle", "zips", "zip", "piz", "zstd"] = Field(
        "none",
        description="EXR codec, all lossless: none reads fastest; zip is ~4x smaller; zstd needs OpenEXR "
        ">= 3.4 readers (not OpenCV or Blender 5); docs/FORMAT.md 'Compression'",
    )
    half_float: bool = Field(False, description="store rgb and normals as 16-bit half floats (lossy: 11-bit mantissa)")

    @field_validator("compression")
    @classmethod
    def _codec_available(cls, value: str) -> str:
        from ..exr import COMPRESSIONS

        if value not in COMPRESSIONS:
            raise ValueError(f"{value!r} is not in this OpenEXR (it has {', '.join(sorted(COMPRESSIONS))})")
        return value

    def modalities(self) -> list[str]:
        names = ("rgb", "depth", "normals", "instance", "semantic", "flow_fw", "flow_bw", "boundary")
        return [n for n in names if getattr(self, n)]
