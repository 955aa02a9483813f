"""The ``[[sensors]]`` spec tables: cameras and stereo pairs on a rig, multizone ToF, event and lens parameters.

The rig follows the ``[camera]`` trajectory: its pose at frame f is the pose ``[camera].motion`` gives,
in the OpenCV camera frame (x right, y down, z forward). Each camera sensor is mounted on the rig by
6-DoF extrinsics (``position`` in metres, ``rotation`` XYZ Euler degrees, both in the rig frame);
a ToF is mounted on the camera it is ``attach``-ed to (extrinsics relative to that camera).
Without camera sensors the scene keeps its single camera ``cam0`` (the rig itself).

This is schema only (plus :func:`check_rig`, the checks that need ``[camera]`` too); the sensor models that
read these tables live in :mod:`worldgen.sensors`, which imports them from here.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import AfterValidator, Field, model_validator

from ..randomness import Num
from .base import Strict as _Strict

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_]*$"  # appears in file names {scene}-{camera}-{frame}: no '-'
DEFAULT_CAMERA = "cam0"


Vec3f = tuple[float, float, float]
MAX_SIDE, MAX_PIXELS = 16384, 1 << 25  # 32 Mpx: one frame's ground truth (float64 rays, hits, flow) fits in ~10 GB


def check_resolution(resolution) -> None:
    """One camera image's size: each side in [1, MAX_SIDE] and at most MAX_PIXELS pixels (fits in memory)."""
    w, h = resolution
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise ValueError(f"resolution must be [W, H] with 1 <= W, H <= {MAX_SIDE}, got {list(resolution)}")
    if w * h > MAX_PIXELS:
        raise ValueError(
            f"resolution {w}x{h} is {w * h / 1e6:.0f} Mpx, more than one frame may have "
            f"({MAX_PIXELS / 1e6:.1f} Mpx: its ground truth must fit in a worker's memory)"
        )


class LensSpec(_Strict):
    """Post-render lens and sensor effects (docs/FORMAT.md "Lens and sensor effects").

    Geometric effects (Brown-Conrady distortion) remap every image modality with one mapping;
    photometric ones (chromatic aberration, vignetting, bloom, exposure, noise, gamma) touch rgb only.
    """

    k1: float = Field(0.0, description="radial distortion (OpenCV): k1 < 0 barrel, k1 > 0 pincushion")
    k2: float = 0.0
    k3: float = 0.0
    p1: float = Field(0.0, description="tangential distortion (OpenCV)")
    p2: float = 0.0
    chromatic_aberration: float = Field(
        0.0, ge=-0.05, le=0.05, description="lateral CA: red is scaled radially by 1 + c, blue by 1 - c, green stays"
    )
    vignetting: float = Field(0.0, ge=0.0, le=1.0, description="blend towards the cos^4 law: gain = 1 - v + v cos^4")
    bloom: float = Field(0.0, ge=0.0, description="strength of the glow around pixels above bloom_threshold")
    bloom_threshold: float = Field(0.9, ge=0.0, description="linear rgb level where glare starts")
    bloom_sigma: float = Field(0.01, gt=0.0, le=0.5, description="glow radius (Gaussian sigma) / image diagonal")
    exposure: float = Field(0.0, ge=-16.0, le=16.0, description="stops: rgb x 2^exposure")
    full_well: float | None = Field(None, gt=0.0, description="electrons at rgb = 1: switches on Poisson shot noise")
    read_noise: float = Field(0.0, ge=0.0, description="Gaussian read noise, electrons RMS (needs full_well)")
    gamma: float = Field(1.0, gt=0.0, le=10.0, description="rgb = clip(x, 0, 1)^(1/gamma); 1 keeps rgb linear")

    @model_validator(mode="after")
    def _check(self):
        if self.read_noise > 0 and self.full_well is None:
            raise ValueError("read_noise is in electrons: give full_well too")
        return self

    def distortion(self) -> tuple[float, float, float, float, float]:
        """OpenCV's coefficient order (k1, k2, p1, p2, k3)."""
        return (self.k1, self.k2, self.p1, self.p2, self.k3)

    @property
    def geometric(self) -> bool:
        return any(c != 0.0 for c in self.distortion())


class EventSpec(_Strict):
    """A DVS pixel model; parameter names and defaults follow v2e (ESIM's ``log_eps``).

    An event of polarity +1 (-1) fires when log(I + log_eps) has risen (fallen) by the pixel's
    threshold since its last event; thresholds are drawn per pixel from N(pos_thres, sigma_thres)
    (resp. neg_thres), clipped at 0.01.
    """

    pos_thres: float = Field(0.2, gt=0.0, description="ON threshold, log-intensity units")
    neg_thres: float = Field(0.2, gt=0.0, description="OFF threshold, log-intensity units")
    sigma_thres: float = Field(0.03, ge=0.0, description="per-pixel threshold mismatch (std dev)")
    refractory_period_s: float = Field(0.0005, ge=0.0, description="seconds a pixel stays blind after an event")
    leak_rate_hz: float = Field(0.01, ge=0.0, description="ON leak events per pixel per second (reference drift)")
    shot_noise_rate_hz: float = Field(0.001, ge=0.0, description="random events per pixel per second, both polarities")
    log_eps: float = Field(0.001, gt=0.0, description="log(I + log_eps): keeps black pixels finite (ESIM)")
    subframes: int | Literal["adaptive"] = Field(
        "adaptive",
        description="renders per frame interval, or 'adaptive': enough that no pixel moves more than "
        "max_pixel_motion between sub-frames (from the exact flow)",
    )
    max_pixel_motion: float = Field(1.0, gt=0.0, description="pixels per sub-frame, for subframes = 'adaptive'")
    max_subframes: int = Field(64, ge=1, le=4096, description="cap on adaptive sub-frames per frame interval")
    event_frames: bool = Field(True, description="write event_frame (per-frame ON/OFF counts)")
    voxel_bins: int = Field(0, ge=0, le=64, description="B > 0 writes event_voxel with B temporal bins")

    @model_validator(mode="after")
    def _check(self):
        if isinstance(self.subframes, int) and self.subframes < 1:
            raise ValueError(f"subframes must be >= 1 or 'adaptive', got {self.subframes}")
        return self


class CameraSensor(_Strict):
    """An RGB camera on the rig; it writes every ``[outputs]`` modality (and events/lens effects if given)."""

    kind: Literal["camera"]
    name: str = Field(pattern=NAME_PATTERN, description="camera name (letters, digits, _), used in file names")
    position: Vec3f = Field((0.0, 0.0, 0.0), description="metres, in the rig frame (OpenCV axes)")
    rotation: Vec3f = Field((0.0, 0.0, 0.0), description="XYZ Euler angles, degrees, in the rig frame")
    resolution: list[int] | None = Field(None, min_length=2, max_length=2, description="[W, H]; default [camera]'s")
    fov: float | None = Field(None, gt=0, lt=180, description="horizontal fov, degrees; default [camera]'s")
    lens: LensSpec | None = None
    events: EventSpec | None = None

    @model_validator(mode="after")
    def _check_resolution(self):
        if self.resolution is not None:
            check_resolution(self.resolution)
        return self

    def camera_names(self) -> list[str]:
        return [self.name]


class StereoSensor(CameraSensor):
    """A rectified stereo pair ``{name}_left`` / ``{name}_right``: the right camera sits ``baseline`` metres
    along the left camera's +x axis with the same orientation and intrinsics."""

    kind: Literal["stereo"]  # type: ignore[assignment]  # the union's discriminator: each subclass its own tag
    baseline: float = Field(gt=0.0, description="metres between the optical centres")
    disparity: bool = Field(True, description="write disparity = fx * baseline / depth for both cameras")

    def camera_names(self) -> list[str]:
        return [f"{self.name}_left", f"{self.name}_right"]


TOF_MAX_RATE_HZ = {8: 15.0, 4: 60.0}  # VL53L5CX datasheet: 8x8 up to 15 Hz, 4x4 up to 60 Hz


class RealisticTof(_Strict):
    """The realistic VL53L5CX model (docs/FORMAT.md "ToF, realistic model"): photon counts from each ray's
    reflectance, incidence and distance; range noise, the no-target threshold and the two reported targets
    follow from the zone's signal and ambient counts; readings at the sensor's own rate, not the camera's.

    Opt-in (a ``[sensors.realistic]`` table): without it the ToF is the exact model and writes the same bytes.
    """

    rate_hz: float | None = Field(
        None, gt=0.0, description="ranging frequency; default the datasheet maximum: 15 Hz (8x8), 60 Hz (4x4)"
    )
    signal_photons: float = Field(
        1000.0,
        gt=0.0,
        description="signal photons per zone and reading from a "
        "Lambertian reflectance-1 target at 1 m, normal incidence, filling the zone",
    )
    ambient: Num(ge=0.0) = Field(
        0.0,
        description="ambient photons per zone and reading, in units of "
        "signal_photons (0 dark room, ~0.05 office light, >= 0.5 daylight); drawn per scene",
    )
    pulse_width: float = Field(
        0.1,
        gt=0.0,
        description="range spread of one return (pulse and jitter, 1 sigma), "
        "metres: a return of N photons has range noise "
        "pulse_width * sqrt(N + ambient) / N",
    )
    min_snr: float = Field(
        4.0, gt=0.0, description="a return is a target only when N / sqrt(N + ambient) reaches this, else status 255"
    )
    max_sigma: float = Field(
        0.25,
        gt=0.0,
        description="metres; a target whose range noise exceeds it gets status 3 (sigma too high) and no value",
    )
    specular_ratio: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="how much of a metallic surface reflects as a "
        "mirror lobe (returns only near normal incidence) instead of diffusely",
    )

    def rate(self, zones: int) -> float:
        return self.rate_hz if self.rate_hz is not None else TOF_MAX_RATE_HZ[zones]


MAX_TOF_BINS = 1 << 16  # a zone's histogram; 8x8 zones x 65536 float32 bins = 16 MB per reading


class TofSensor(_Strict):
    """A VL53L5CX-like multizone time-of-flight sensor, read out with the samples of the camera it is attached to."""

    kind: Literal["tof"]
    name: str = Field(pattern=NAME_PATTERN)
    attach: str = Field(DEFAULT_CAMERA, description="camera whose samples carry this reading (stereo: NAME_left)")
    position: Vec3f = Field((0.0, 0.0, 0.0), description="metres, relative to the attached camera (OpenCV axes)")
    rotation: Vec3f = Field((0.0, 0.0, 0.0), description="XYZ Euler degrees, relative to the attached camera")
    zones: Literal[4, 8] = Field(8, description="zones per side (8x8 or 4x4)")
    fov: float = Field(45.0, gt=0, lt=120, description="square field of view, degrees (45 x 45, 63 diagonal)")
    samples_per_zone: int = Field(16, ge=1, le=128, description="rays per zone side cast to build the histograms")
    max_range: float = Field(4.0, gt=0.0, description="metres; returns beyond are lost")
    bin_width: float = Field(0.04, gt=0.0, description="histogram bin and output quantum, metres")
    min_returns: float = Field(
        0.05,
        ge=0.0,
        le=1.0,
        description="fraction of a zone's rays that must return in range, else status 255 (no target)",
    )
    inverse_square: bool = Field(
        True, description="weight each return by (1 m / depth)^2, so nearer targets are stronger; false counts rays"
    )
    noise_sigma: Num(ge=0.0) = Field(0.0, description="Gaussian noise on the value, metres (drawn per scene)")
    zone_dropout: Num(ge=0.0, le=1.0) = Field(0.0, description="probability a zone has no signal (status 1)")
    frame_dropout: Num(ge=0.0, le=1.0) = Field(0.0, description="probability a whole reading has no signal")
    image: bool = Field(True, description="write tof_image: each zone's value painted over its pixels")
    realistic: RealisticTof | None = Field(
        None,
        description="the realistic VL53L5CX model (photon counts, "
        "multi-target, sensor timing); absent: the exact model",
    )

    @model_validator(mode="after")
    def _check(self):
        bins = self.max_range / self.bin_width
        if not bins <= MAX_TOF_BINS:  # also catches an overflow to inf
            raise ValueError(f"max_range / bin_width = {bins:.3g} histogram bins, more than {MAX_TOF_BINS}")
        if abs(bins - round(bins)) > 1e-9 * bins or round(bins) < 1:
            raise ValueError(f"max_range {self.max_range} is not a whole number of bin_width {self.bin_width}")
        if self.realistic is not None:
            if not self.inverse_square:
                raise ValueError(
                    "inverse_square = false counts rays: the realistic model's photon counts need "
                    "the (1 m / z)^2 fall-off"
                )
            if self.noise_sigma != 0.0:
                raise ValueError(
                    "noise_sigma is the exact model's noise: the realistic model derives its noise "
                    "from signal and ambient photons (drop noise_sigma or [sensors.realistic])"
                )
            if self.realistic.rate(self.zones) > TOF_MAX_RATE_HZ[self.zones]:
                raise ValueError(
                    f"realistic.rate_hz: a VL53L5CX ranges {self.zones}x{self.zones} zones at most at "
                    f"{TOF_MAX_RATE_HZ[self.zones]:g} Hz, got {self.realistic.rate_hz:g}"
                )
        return self

    @property
    def bins(self) -> int:
        return int(round(self.max_range / self.bin_width))

    def half_angle(self) -> float:
        return math.radians(self.fov) / 2


AnySensor = Annotated[CameraSensor | StereoSensor | TofSensor, Field(discriminator="kind")]


def _check_sensors(sensors: list) -> list:
    cams = [n for s in sensors if s.kind != "tof" for n in s.camera_names()] or [DEFAULT_CAMERA]
    seen: set[str] = set()
    for i, s in enumerate(sensors):
        names = s.camera_names() if s.kind != "tof" else [s.name]
        for n in names:
            if n in seen:
                raise ValueError(f"[{i}]: name {n!r} is used twice")
            seen.add(n)
    attached: dict[str, str] = {}
    for i, s in enumerate(sensors):
        if s.kind != "tof":
            continue
        if s.attach not in cams:
            raise ValueError(f"[{i}].attach: no camera named {s.attach!r} (cameras: {', '.join(cams)})")
        if s.attach in attached:
            raise ValueError(f"[{i}].attach: camera {s.attach!r} already carries ToF {attached[s.attach]!r}")
        if s.name == DEFAULT_CAMERA or s.name in cams:
            raise ValueError(f"[{i}].name: {s.name!r} is a camera name")
        attached[s.attach] = s.name
    return sensors


Sensors = Annotated[list[AnySensor], AfterValidator(_check_sensors)]


def check_rig(camera_model: str, sensors: list) -> None:
    """Raise ValueError (one line, naming the camera) for a rig the ``[camera]`` model cannot carry."""
    if camera_model == "pinhole":
        return
    for s in sensors:
        if not isinstance(s, CameraSensor):
            continue
        name = s.camera_names()[0]  # a stereo pair's first camera is its left one
        stereo = isinstance(s, StereoSensor)
        if stereo or s.resolution is not None or s.fov is not None:
            what = "a stereo pair" if stereo else "a resolution/fov override"
            raise ValueError(f"sensors: camera {name!r}: {what} needs camera.model = 'pinhole' (got {camera_model!r})")
        if s.lens is not None and (s.lens.geometric or s.lens.chromatic_aberration or s.lens.vignetting):
            raise ValueError(
                f"sensors: camera {name!r}: distortion, chromatic aberration and vignetting need "
                f"camera.model = 'pinhole' (got {camera_model!r})"
            )
