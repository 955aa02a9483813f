"""The scene's cameras from the ``[[sensors]]`` rig, and the per-camera table of dataset.json.

The ``[camera]`` trajectory is the rig's pose; a camera sensor's pose at frame f is
``rig_pose[f] @ camera_to_rig``. Cameras that override neither ``resolution`` nor ``fov`` inherit
everything of the ``[camera]`` camera (projection model, zoom, depth of field) and change only
name and pose; an override makes a pinhole with that resolution and horizontal fov.
"""

from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np
from scipy.spatial.transform import Rotation

from ..scene import Camera
from ..spec.sensors import DEFAULT_CAMERA, CameraSensor, StereoSensor, TofSensor

# Random stream of a scene reserved for sensors (generators.common uses 0-2); each sensor and purpose
# gets its own child stream keyed by a hash of the sensor name, so adding a sensor changes no other.
STREAM_SENSORS = 3


def extrinsic(position, rotation_deg) -> np.ndarray:
    """4x4 child-to-parent transform from a position (metres) and XYZ Euler angles (degrees)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rotation_deg, degrees=True).as_matrix()
    T[:3, 3] = position
    return T


@dataclasses.dataclass(frozen=True)
class RigCamera:
    """One camera of the rig as the spec defines it (before any scene exists)."""

    name: str
    sensor: CameraSensor | None  # None: the default camera cam0
    camera_to_rig: np.ndarray
    stereo: dict | None = None  # {"partner", "side", "baseline"}
    tof: TofSensor | None = None


def rig_cameras(spec) -> list[RigCamera]:
    """Every camera of the dataset, in order; the default single ``cam0`` when no camera sensor is given."""
    tofs = {s.attach: s for s in spec.sensors if isinstance(s, TofSensor)}
    out = []
    for s in spec.sensors:
        if isinstance(s, StereoSensor):
            left, right = s.camera_names()
            T_left = extrinsic(s.position, s.rotation)
            T_right = T_left @ extrinsic((s.baseline, 0.0, 0.0), (0.0, 0.0, 0.0))
            out.append(
                RigCamera(left, s, T_left, {"partner": right, "side": "left", "baseline": s.baseline}, tofs.get(left))
            )
            out.append(
                RigCamera(
                    right, s, T_right, {"partner": left, "side": "right", "baseline": s.baseline}, tofs.get(right)
                )
            )
        elif isinstance(s, CameraSensor):
            out.append(RigCamera(s.name, s, extrinsic(s.position, s.rotation), None, tofs.get(s.name)))
    return out or [RigCamera(DEFAULT_CAMERA, None, np.eye(4), None, tofs.get(DEFAULT_CAMERA))]


def find(spec, name: str) -> RigCamera:
    for rc in rig_cameras(spec):
        if rc.name == name:
            return rc
    raise KeyError(f"no camera named {name!r}")


def _overrides(sensor: CameraSensor | None) -> bool:
    return sensor is not None and (sensor.resolution is not None or sensor.fov is not None)


def sensor_intrinsics(spec, rc: RigCamera) -> tuple[int, int, np.ndarray] | None:
    """(W, H, K) of a camera that overrides resolution or fov; None when it inherits [camera]'s."""
    if not _overrides(rc.sensor):
        return None
    cam = spec.camera
    model = getattr(cam, "model", "pinhole")
    if model != "pinhole":
        raise ValueError(
            f"sensors: camera {rc.name!r} overrides resolution/fov, which needs camera.model = "
            f"'pinhole' (got {model!r}); mount it with the [camera] intrinsics instead"
        )
    w, h = rc.sensor.resolution or cam.resolution
    if rc.sensor.fov is not None:
        fov = math.radians(rc.sensor.fov)
    elif cam.fx is not None:
        fov = 2 * math.atan(cam.resolution[0] / 2 / cam.fx)
    else:
        fov = math.radians(cam.fov or 60.0)
    f = (w / 2) / math.tan(fov / 2)
    return w, h, np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])


def camera_size(spec, rc: RigCamera) -> tuple[int, int]:
    own = sensor_intrinsics(spec, rc)
    return (own[0], own[1]) if own is not None else tuple(spec.camera.resolution)


def mount(spec, base: Camera) -> list[Camera]:
    """The scene's cameras: ``base`` (the rig trajectory camera) alone, or each rig camera riding on it."""
    rigs = rig_cameras(spec)
    if len(rigs) == 1 and rigs[0].sensor is None:
        return [base]
    cameras = []
    for rc in rigs:
        poses = base.poses @ rc.camera_to_rig
        own = sensor_intrinsics(spec, rc)
        if own is None:
            cam = dataclasses.replace(base, name=rc.name, poses=poses)
        else:
            w, h, K = own
            cam = dataclasses.replace(base, name=rc.name, poses=poses, width=w, height=h, K=K)
            if getattr(cam, "K_frames", None) is not None:
                cam = dataclasses.replace(cam, K_frames=None)  # own fixed intrinsics replace [camera]'s zoom
        if rc.stereo is not None and getattr(cam, "model", "pinhole") != "pinhole":
            raise ValueError(
                f"sensors: stereo camera {rc.name!r} needs a pinhole camera.model (disparity is "
                f"defined for a rectified pinhole pair)"
            )
        cameras.append(cam)
    return cameras


def tof_camera(tof: TofSensor, host: Camera) -> Camera:
    """The ToF's own narrow pinhole camera: ``zones x samples_per_zone`` square pixels over its fov,
    posed by the host's poses and the ToF-to-host extrinsics."""
    n = tof.zones * tof.samples_per_zone
    f = (n / 2) / math.tan(tof.half_angle())
    K = np.array([[f, 0.0, n / 2], [0.0, f, n / 2], [0.0, 0.0, 1.0]])
    return Camera(name=tof.name, width=n, height=n, K=K, poses=host.poses @ extrinsic(tof.position, tof.rotation))


def sensor_rng(seed: int, scene: int, name: str, purpose: int, frame: int = 0) -> np.random.Generator:
    """The generator of sensor ``name``'s randomness of kind ``purpose`` at ``frame`` of a scene."""
    key = (scene, STREAM_SENSORS, zlib.crc32(name.encode()), purpose, frame)
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=key))
