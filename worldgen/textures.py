"""Photo textures for generated surfaces, offline: scikit-image's bundled photos (the Cycles renderer's source).

A photo is written once as a PNG into the cache (``$WORLDGEN_CACHE/textures``, else the system temp
folder) so a :class:`~worldgen.scene.Material` can name it by path; the bytes depend only on the name.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import trimesh

from .cache import cache_dir, write_atomic
from .format import png_bytes

PHOTOS = ("brick", "grass", "gravel", "coffee", "chelsea", "astronaut", "rocket", "hubble_deep_field")
SIZE = 256  # longest side of the written PNG


def _photo(name: str) -> np.ndarray:
    """The bundled photo as uint8 RGB, longest side SIZE."""
    import cv2
    from skimage import data

    if name not in PHOTOS:
        raise ValueError(f"unknown photo texture {name!r}; known: {', '.join(PHOTOS)}")
    img = np.asarray(getattr(data, name)())
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3]
    scale = SIZE / max(img.shape[:2])
    if scale < 1:
        img = cv2.resize(img, (round(img.shape[1] * scale), round(img.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(img.astype(np.uint8))


def photo_texture(name: str) -> tuple[str, tuple[float, float, float]]:
    """(PNG path, mean linear colour) of a bundled photo; the colour is what the ray-cast preview shades with."""

    folder = cache_dir("textures") or Path(tempfile.gettempdir()) / "worldgen-textures"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.png"
    img = _photo(name)
    if not path.is_file():
        write_atomic(path, png_bytes(img))
    linear = (img.astype(np.float64) / 255.0) ** 2.2
    return str(path), tuple(float(c) for c in linear.reshape(-1, 3).mean(axis=0))


def planar_uv(mesh: trimesh.Trimesh, axes: tuple[int, int], tile: float) -> trimesh.Trimesh:
    """``mesh`` with UVs projected on two of its local axes, one texture copy per ``tile`` metres."""
    v = np.asarray(mesh.vertices)
    uv = np.stack([v[:, axes[0]], v[:, axes[1]]], axis=1) / tile
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv)
    return mesh
