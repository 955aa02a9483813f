"""[camera]: resolution, intrinsics, projection model, optics and motion."""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, model_validator

from ..randomness import Num
from .base import Strict, Vec3
from .sensors import check_resolution


class StaticMotion(Strict):
    position: Vec3 = (3.0, 0.0, 1.5)
    look_at: Vec3 = (0.0, 0.0, 0.0)


class OrbitMotion(Strict):
    radius: Num(gt=0.0) = 3.0
    height: Num() = 1.5
    target: Vec3 = (0.0, 0.0, 0.2)
    start_angle: Num() = 0.0  # degrees
    degrees_per_second: Num() = 20.0


class FlyThroughMotion(Strict):
    start: Vec3 = (-3.0, -3.0, 1.5)
    end: Vec3 = (3.0, 3.0, 1.5)
    look_at: Vec3 | None = Field(None, description="fixed target; default: look along the direction of travel")


class HoverMotion(Strict):
    position: Vec3 = (2.5, 0.0, 1.5)
    look_at: Vec3 = (0.0, 0.0, 0.0)
    jitter: Num(ge=0.0) = 0.01  # metres, per-frame Gaussian position noise (sigma)
    look_jitter: Num(ge=0.0) = 0.01  # metres, per-frame Gaussian noise on the target


class Keyframe(Strict):
    frame: int = Field(ge=0)
    position: Vec3
    look_at: Vec3


class KeyframeMotion(Strict):
    interpolation: Literal["linear", "bezier"] = "linear"
    points: list[Keyframe] = Field(min_length=1)

    @model_validator(mode="after")
    def _increasing(self):
        frames = [k.frame for k in self.points]
        if any(b <= a for a, b in zip(frames, frames[1:])):
            raise ValueError(f"keyframe frames must be strictly increasing, got {frames}")
        return self


Motion = Literal["static", "orbit", "fly_through", "hover", "keyframes"]
CameraModel = Literal["pinhole", "orthographic", "fisheye_equidistant", "fisheye_equisolid", "equirectangular"]


class FovKeyframe(Strict):
    frame: int = Field(ge=0)
    fov: float = Field(gt=0, lt=180, description="horizontal field of view at this frame, degrees")


class CameraSpec(Strict):
    resolution: list[int] = Field([320, 240], min_length=2, max_length=2, description="[W, H] in pixels")
    fov: float | None = Field(None, gt=0, lt=180, description="horizontal field of view, degrees (default 60)")
    fx: float | None = Field(None, gt=0)
    fy: float | None = Field(None, gt=0)
    cx: float | None = None
    cy: float | None = None
    motion: Motion = "orbit"
    static: StaticMotion | None = None
    orbit: OrbitMotion | None = None
    fly_through: FlyThroughMotion | None = None
    hover: HoverMotion | None = None
    keyframes: KeyframeMotion | None = None
    model: CameraModel = Field("pinhole", description="projection model (docs/FORMAT.md: how K is read per model)")
    metres_per_pixel: float | None = Field(
        None, gt=0, description="orthographic: ground sampling distance (default 0.01)"
    )
    fisheye_fov: float | None = Field(
        None,
        gt=0,
        le=360,
        description="fisheye: full field of view of the image circle across the width, degrees (default 180)",
    )
    fov_keyframes: list[FovKeyframe] | None = Field(
        None, min_length=1, description="pinhole zoom: fov per keyframe; the focal length is linear in between"
    )
    fstop: float | None = Field(None, gt=0, description="aperture f-number: depth of field in the path tracer")
    focus_distance: float | None = Field(None, gt=0, description="metres; with fstop")

    @model_validator(mode="after")
    def _check(self):
        check_resolution(self.resolution)
        if self.metres_per_pixel is not None and self.model != "orthographic":
            raise ValueError(f"metres_per_pixel is for model = 'orthographic', not {self.model!r}")
        if self.fisheye_fov is not None and not self.model.startswith("fisheye"):
            raise ValueError(f"fisheye_fov is for the fisheye models, not {self.model!r}")
        if self.fov_keyframes is not None:
            if self.model != "pinhole" or self.fov is not None or self.fx is not None:
                raise ValueError("fov_keyframes needs model = 'pinhole' and replaces fov and fx/fy/cx/cy")
            frames = [k.frame for k in self.fov_keyframes]
            if any(b <= a for a, b in zip(frames, frames[1:])):
                raise ValueError(f"fov_keyframes frames must be strictly increasing, got {frames}")
        if (self.fstop is None) != (self.focus_distance is None):
            raise ValueError("fstop and focus_distance must be given together (depth of field)")
        explicit = [k for k in ("fx", "fy", "cx", "cy") if getattr(self, k) is not None]
        if explicit and self.fov is not None:
            raise ValueError("give either fov or fx/fy/cx/cy, not both")
        if explicit and len(explicit) != 4:
            missing = sorted({"fx", "fy", "cx", "cy"} - set(explicit))
            raise ValueError(f"fx/fy/cx/cy must be given together (missing {', '.join(missing)})")
        for name in ("static", "orbit", "fly_through", "hover", "keyframes"):
            if name != self.motion and getattr(self, name) is not None:
                raise ValueError(f"[camera.{name}] is given but camera.motion is {self.motion!r}")
        if self.motion == "keyframes" and self.keyframes is None:
            raise ValueError("camera.motion = 'keyframes' needs a [camera.keyframes] table with points")
        return self

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels, read as ``model`` reads them (worldgen.camera_models)."""
        w, h = self.resolution
        if self.fx is not None and self.fy is not None and self.cx is not None and self.cy is not None:
            return self.fx, self.fy, self.cx, self.cy  # given together (checked above)
        if self.model == "orthographic":
            f = 1.0 / (self.metres_per_pixel or 0.01)
            return f, f, w / 2, h / 2
        if self.model.startswith("fisheye"):
            half = math.radians(self.fisheye_fov or 180.0) / 2
            f = (w / 2) / (half if self.model == "fisheye_equidistant" else 2.0 * math.sin(half / 2))
            return f, f, w / 2, h / 2
        if self.model == "equirectangular":
            return w / (2 * math.pi), h / math.pi, w / 2, h / 2
        fov = 60.0 if self.fov is None else self.fov
        if self.fov_keyframes is not None:
            fov = self.fov_keyframes[0].fov
        f = (w / 2) / math.tan(math.radians(fov) / 2)
        return f, f, w / 2, h / 2

    def focal_lengths(self, frames: int) -> list[float] | None:
        """Per-frame focal length in pixels from ``fov_keyframes`` (linear in f, held outside), else None."""
        if self.fov_keyframes is None:
            return None
        w = self.resolution[0]
        keys = [k.frame for k in self.fov_keyframes]
        f = [(w / 2) / math.tan(math.radians(k.fov) / 2) for k in self.fov_keyframes]
        out = []
        for t in range(frames):
            j = sum(1 for k in keys if k <= t)
            if j == 0 or j == len(keys):
                out.append(f[0] if j == 0 else f[-1])
            else:
                a = (t - keys[j - 1]) / (keys[j] - keys[j - 1])
                out.append(f[j - 1] + a * (f[j] - f[j - 1]))
        return out

    def motion_params(self):
        defaults = {"static": StaticMotion, "orbit": OrbitMotion, "fly_through": FlyThroughMotion, "hover": HoverMotion}
        params = getattr(self, self.motion)
        return params if params is not None else defaults[self.motion]()
