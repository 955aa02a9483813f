"""Pieces every generator shares: the spec's camera and sun, each from its own random stream."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..randomness import draw, scene_rng
from ..scene import Camera, Light, Scene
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
    focals = cam.focal_lengths(spec.dataset.frames)  # zoom: per-frame K
    K_frames = None
    if focals is not None:
        K_frames = np.repeat(K[None], len(focals), axis=0)
        K_frames[:, 0, 0] = K_frames[:, 1, 1] = focals
    max_angle = min(math.pi, math.radians(cam.fisheye_fov or 180.0) / 2) if cam.model.startswith("fisheye") else math.pi
    return Camera(
        name="cam0",
        width=w,
        height=h,
        K=K,
        poses=poses,
        model=cam.model,
        max_angle=max_angle,
        K_frames=K_frames,
        fstop=cam.fstop,
        focus_distance=cam.focus_distance,
    )


def mount_rig(spec: Spec, scene: Scene) -> Scene:
    """The scene with its first camera (the [camera] trajectory) replaced by the [[sensors]] rig riding on it.

    Without camera sensors the scene is returned unchanged (its camera is cam0). Called by
    :func:`worldgen.generators.generate_scene`, so every generator gets rigs without knowing of them.
    """
    from ..sensors.rig import mount

    if not scene.cameras:
        return scene
    cameras = mount(spec, scene.cameras[0])
    if len(cameras) == 1 and cameras[0] is scene.cameras[0]:
        return scene
    return dataclasses.replace(scene, cameras=cameras + list(scene.cameras[1:]))


def make_sun(spec: Spec, index: int) -> Light:
    rng = scene_rng(spec.dataset.seed, index, STREAM_LIGHT)
    el, az = math.radians(draw(spec.light.elevation, rng)), math.radians(draw(spec.light.azimuth, rng))
    towards_sun = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el))
    return Light(
        kind="sun",
        color=tuple(spec.light.color),
        power=draw(spec.light.power, rng),
        direction=tuple(-c for c in towards_sun),
    )
