"""Pieces every generator shares: the spec's camera and sun, each from its own random stream."""

from __future__ import annotations

import math

import numpy as np

from ..randomness import draw, scene_rng
from ..scene import Camera, Light
from ..spec import Spec
from ..trajectory import camera_poses

# Independent random streams of one scene: changing the camera spec leaves the layout unchanged.
STREAM_LAYOUT, STREAM_CAMERA, STREAM_LIGHT = 0, 1, 2


def make_camera(spec: Spec, index: int) -> Camera:
    cam = spec.camera
    fx, fy, cx, cy = cam.intrinsics()
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    poses = camera_poses(cam, spec.dataset.frames, spec.dataset.fps, scene_rng(spec.dataset.seed, index, STREAM_CAMERA))
    w, h = cam.resolution
    return Camera(name="cam0", width=w, height=h, K=K, poses=poses)


def make_sun(spec: Spec, index: int) -> Light:
    rng = scene_rng(spec.dataset.seed, index, STREAM_LIGHT)
    el, az = math.radians(draw(spec.light.elevation, rng)), math.radians(draw(spec.light.azimuth, rng))
    towards_sun = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
    return Light(kind="sun", color=tuple(spec.light.color), power=draw(spec.light.power, rng),
                 direction=tuple(-c for c in towards_sun))
