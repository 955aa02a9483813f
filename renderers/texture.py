"""Opt-in surface texture for the ray-cast preview RGB (``render.raycast.textures``).

Why: the preview shades each object with one flat colour, so its RGB carries no texture a flow network
could learn correspondence from. The path tracer has textures but costs orders of magnitude more. Two
modes add texture to the albedo only (the geometric modalities never read it):

- ``uv``: objects whose material names an image and whose mesh has per-vertex UVs show that image,
  looked up bilinearly (wrapping, like Cycles' repeat) at the barycentric UV of each hit, linearised with
  gamma 2.2 (the mean :func:`worldgen.textures.photo_texture` reports is the same linear colour), from the
  level of its mip-map pyramid that matches the pixel's footprint (below);
- ``all``: ``uv``, and every other object's base colour is modulated by a solid value noise of its
  *local* coordinates (three octaves, 0.12 / 0.045 / 0.018 m cells, factor 0.1-1.9), seeded by its
  instance id, so the pattern moves rigidly with the object and the ground-truth flow stays exact for it.

``none`` (the default) never calls this module: the preview's bytes are unchanged.

Why the mip-map: one ray per pixel samples the image at one point. Where a pixel covers many texels (a
photo tiled every 1.5 m seen from 3 m at 160x120 puts ~9 texels across a pixel), a point sample is a random
texel, and a camera move of a fraction of a pixel draws another: consecutive frames of a static wall are
then independent noise, which no optical flow can match (warped by the exact flow, the gap wall's frames
differed almost as much as unwarped ones). So the lookup is trilinear in a pyramid of box-filtered
halvings, at level log2(footprint x texels per metre), the footprint being the hit's distance over the
focal length, widened by 1/sqrt(cos) of the incidence angle (the geometric mean of a pixel's two axes on a
slanted surface). A magnified image (footprint under a texel) reads level 0: plain bilinear, as before.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

MODES = ("none", "uv", "all")
NOISE_CELLS = (0.12, 0.045, 0.018)  # metres per lattice cell, coarse to fine
NOISE_WEIGHTS = (0.5, 0.3, 0.2)
NOISE_CONTRAST = 1.8  # factor = 1 + CONTRAST * (noise - 0.5), at least NOISE_FLOOR, around the base colour
NOISE_FLOOR = 0.1


@lru_cache(maxsize=32)
def load_linear(path: str) -> np.ndarray:
    """(H, W, 3) float64 linear RGB of an image file (gamma 2.2), read once per process."""
    import cv2

    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"texture: cannot read image {path}")
    return np.ascontiguousarray((img[..., ::-1].astype(np.float64) / 255.0) ** 2.2)


def bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(3, N) colours of ``image`` (H, W, 3) at texture coordinates ``uv`` (2, N), v up (OBJ/Blender), wrapping."""
    h, w = image.shape[:2]
    x = np.mod(uv[0], 1.0) * w - 0.5
    y = np.mod(1.0 - uv[1], 1.0) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    out = np.empty((3, len(x)))
    for c in range(3):
        ch = image[..., c]
        top = ch[y0, x0] * (1 - fx) + ch[y0, x1] * fx
        bottom = ch[y1, x0] * (1 - fx) + ch[y1, x1] * fx
        out[c] = top * (1 - fy) + bottom * fy
    return out


@lru_cache(maxsize=32)
def mip_pyramid(path: str) -> tuple[np.ndarray, ...]:
    """The linear image of ``path`` and its box-filtered halvings (``cv2.INTER_AREA``) down to one texel."""
    import cv2

    levels = [load_linear(path)]
    while max(levels[-1].shape[:2]) > 1:
        h, w = levels[-1].shape[:2]
        levels.append(
            cv2.resize(levels[-1], (max(1, (w + 1) // 2), max(1, (h + 1) // 2)), interpolation=cv2.INTER_AREA)
        )
    return tuple(levels)


def trilinear(levels: tuple[np.ndarray, ...], uv: np.ndarray, level: np.ndarray) -> np.ndarray:
    """(3, N) colours at ``uv`` (2, N) blended between pyramid levels floor(level) and floor(level) + 1."""
    level = np.clip(level, 0.0, len(levels) - 1)
    lo = np.floor(level).astype(np.int64)
    t = level - lo
    out = np.zeros((3, uv.shape[1]))
    for k in np.unique(lo):
        sel = np.flatnonzero(lo == k)
        out[:, sel] += (1.0 - t[sel]) * bilinear(levels[k], uv[:, sel])
        up = sel[t[sel] > 0]
        if len(up):
            out[:, up] += t[up] * bilinear(levels[min(k + 1, len(levels) - 1)], uv[:, up])
    return out


def texels_per_metre(vertices: np.ndarray, uv: np.ndarray, corners: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(N,) texels of a (W, H) image per metre of surface on each face (its three vertex indices ``corners``)."""
    e1, e2 = vertices[corners[:, 1]] - vertices[corners[:, 0]], vertices[corners[:, 2]] - vertices[corners[:, 0]]
    d1, d2 = uv[corners[:, 1]] - uv[corners[:, 0]], uv[corners[:, 2]] - uv[corners[:, 0]]
    world = np.linalg.norm(np.cross(e1, e2), axis=1)
    texel = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) * size[0] * size[1]
    return np.sqrt(texel / np.maximum(world, 1e-300))


def _lattice(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """A value in [0, 1) per integer lattice point and seed (a splitmix64 finaliser of the packed key)."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)) ^ (
            iy.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
        )
        h ^= iz.astype(np.uint64) * np.uint64(0x165667B19E3779F9)
        h ^= seed.astype(np.uint64) * np.uint64(0xD6E8FEB86659FD93)
        h ^= h >> np.uint64(30)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(27)
        h *= np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    return (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def value_noise(points: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """(N,) fractal value noise in [0, 1] at local points (3, N), one pattern per seed (N,)."""
    total = np.zeros(points.shape[1])
    for octave, (cell, weight) in enumerate(zip(NOISE_CELLS, NOISE_WEIGHTS)):
        p = points / cell
        base = np.floor(p)
        f = p - base
        s = f * f * (3.0 - 2.0 * f)  # smoothstep: continuous value and slope across cells
        i = base.astype(np.int64)
        octave_seed = seed * 3 + octave
        acc = np.zeros(points.shape[1])
        for dx in (0, 1):
            wx = s[0] if dx else 1.0 - s[0]
            for dy in (0, 1):
                wy = s[1] if dy else 1.0 - s[1]
                for dz in (0, 1):
                    wz = s[2] if dz else 1.0 - s[2]
                    acc += wx * wy * wz * _lattice(i[0] + dx, i[1] + dy, i[2] + dz, octave_seed)
        total += weight * acc
    return total


def albedo(
    scene,
    mode: str,
    obj: np.ndarray,
    face_local: np.ndarray,
    b1: np.ndarray,
    b2: np.ndarray,
    points: np.ndarray,
    frame: int,
    footprint: np.ndarray | None = None,
) -> np.ndarray:
    """(3, N) albedo of hits on objects ``obj`` (N,), at local faces ``face_local`` with barycentric weights
    ``b1``, ``b2`` of vertices 1 and 2, world hit points (3, N) at ``frame``; ``footprint`` (N,): metres of
    surface one pixel covers at each hit (module docstring; None reads level 0 everywhere)."""
    base = np.array([o.material.base_color for o in scene.objects], dtype=np.float64).reshape(-1, 3)
    out = np.ascontiguousarray(base[obj].T)
    for k in np.unique(obj):
        o = scene.objects[k]
        sel = np.flatnonzero(obj == k)
        uv = getattr(o.mesh.visual, "uv", None)
        if o.material.texture is not None and uv is not None and len(uv) == len(o.mesh.vertices):
            corners = np.asarray(o.mesh.faces, dtype=np.int64)[face_local[sel]]
            uv = np.asarray(uv, dtype=np.float64)
            w1, w2 = b1[sel], b2[sel]
            at = (1.0 - w1 - w2) * uv[corners[:, 0]].T + w1 * uv[corners[:, 1]].T + w2 * uv[corners[:, 2]].T
            levels = mip_pyramid(o.material.texture)
            if footprint is None:
                out[:, sel] = bilinear(levels[0], at)
                continue
            scale = abs(np.linalg.det(o.poses[frame][:3, :3])) ** (1.0 / 3.0)  # local metres -> world metres
            h, w = levels[0].shape[:2]
            density = texels_per_metre(np.asarray(o.mesh.vertices, np.float64), uv, corners, (w, h)) / scale
            level = np.log2(np.maximum(footprint[sel] * density, 1e-12))
            out[:, sel] = trilinear(levels, at, level)
        elif mode == "all":
            world_to_local = np.linalg.inv(o.poses[frame])
            local = world_to_local[:3, :3] @ points[:, sel] + world_to_local[:3, 3:4]
            factor = 1.0 + NOISE_CONTRAST * (value_noise(local, np.full(len(sel), o.instance_id, np.int64)) - 0.5)
            np.maximum(factor, NOISE_FLOOR, out=factor)
            out[:, sel] *= factor
    return out
