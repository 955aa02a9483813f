"""Camera trajectories: per-frame camera-to-world poses from the spec's ``camera.motion``.

Named motions (static, orbit, fly-through, hover with jitter) and keyframes with linear or
cubic Bézier interpolation. Bézier handles are placed automatically (Catmull–Rom tangents,
as Blender's "auto" handles do), so the path passes through every keyframe with a continuous
tangent. Frames before the first or after the last keyframe hold that keyframe.
"""

from __future__ import annotations

import math

import numpy as np

from .randomness import draw
from .spec import CameraSpec, KeyframeMotion
from .transforms import look_at


def camera_poses(cam: CameraSpec, frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """(frames, 4, 4) camera-to-world poses (OpenCV camera frame)."""
    p = cam.motion_params()
    t = np.arange(frames) / fps
    if cam.motion == "static":
        eye, target = np.array(draw(p.position, rng)), np.array(draw(p.look_at, rng))
        return np.stack([look_at(eye, target)] * frames)
    if cam.motion == "orbit":
        radius, height = draw(p.radius, rng), draw(p.height, rng)
        target = np.array(draw(p.target, rng))
        a0, rate = math.radians(draw(p.start_angle, rng)), math.radians(draw(p.degrees_per_second, rng))
        poses = []
        for ti in t:
            a = a0 + rate * ti
            eye = target + np.array([radius * math.cos(a), radius * math.sin(a), height - target[2]])
            poses.append(look_at(eye, target))
        return np.stack(poses)
    if cam.motion == "fly_through":
        start, end = np.array(draw(p.start, rng)), np.array(draw(p.end, rng))
        fixed = None if p.look_at is None else np.array(draw(p.look_at, rng))
        direction = end - start
        s = np.linspace(0.0, 1.0, frames) if frames > 1 else np.zeros(1)
        return np.stack(
            [look_at(start + si * direction, fixed if fixed is not None else start + (si + 1) * direction) for si in s]
        )
    if cam.motion == "hover":
        eye, target = np.array(draw(p.position, rng)), np.array(draw(p.look_at, rng))
        sigma, look_sigma = draw(p.jitter, rng), draw(p.look_jitter, rng)
        noise = rng.normal(0.0, 1.0, size=(frames, 2, 3))
        return np.stack([look_at(eye + sigma * n[0], target + look_sigma * n[1]) for n in noise])
    return keyframe_poses(cam.keyframes, frames, rng)


def keyframe_poses(motion: KeyframeMotion, frames: int, rng: np.random.Generator) -> np.ndarray:
    keys = np.array([k.frame for k in motion.points], dtype=np.float64)
    pos = np.array([draw(k.position, rng) for k in motion.points], dtype=np.float64)
    tgt = np.array([draw(k.look_at, rng) for k in motion.points], dtype=np.float64)
    f = np.arange(frames, dtype=np.float64)
    interp = bezier if motion.interpolation == "bezier" else linear
    eyes, targets = interp(keys, pos, f), interp(keys, tgt, f)
    return np.stack([look_at(e, g) for e, g in zip(eyes, targets)])


def linear(keys: np.ndarray, values: np.ndarray, f: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(f, keys, values[:, d]) for d in range(values.shape[1])], axis=1)


def bezier(keys: np.ndarray, values: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Piecewise cubic Bézier through ``values`` at ``keys`` with Catmull–Rom handles."""
    n = len(keys)
    if n == 1:
        return np.repeat(values[:1], len(f), axis=0)
    tangents = np.zeros_like(values)  # d value / d frame
    tangents[0] = (values[1] - values[0]) / (keys[1] - keys[0])
    tangents[-1] = (values[-1] - values[-2]) / (keys[-1] - keys[-2])
    for i in range(1, n - 1):
        tangents[i] = (values[i + 1] - values[i - 1]) / (keys[i + 1] - keys[i - 1])
    out = np.empty((len(f), values.shape[1]))
    for j, fj in enumerate(np.clip(f, keys[0], keys[-1])):
        i = min(int(np.searchsorted(keys, fj, side="right")) - 1, n - 2)
        span = keys[i + 1] - keys[i]
        s = (fj - keys[i]) / span
        p0, p3 = values[i], values[i + 1]
        p1, p2 = p0 + tangents[i] * span / 3, p3 - tangents[i + 1] * span / 3
        out[j] = (1 - s) ** 3 * p0 + 3 * (1 - s) ** 2 * s * p1 + 3 * (1 - s) * s**2 * p2 + s**3 * p3
    return out
