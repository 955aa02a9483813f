"""Mesh files: parsed, oriented, normalised and validated once, then kept on disk by content hash.

The on-disk entry (``$WORLDGEN_CACHE/assets/<hash>.npz``) holds the processed arrays; a damaged
entry is a miss. In the process, :data:`~worldgen.assets.memory.CACHE` keeps the loaded asset.
"""

from __future__ import annotations

import dataclasses
import io
import json
import warnings
from pathlib import Path

import numpy as np
import trimesh

from ..cache import cache_dir, content_key, write_atomic
from .memory import CACHE
from .model import Asset, AssetError, normalise, one_line, validate
from .mtl import obj_material

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb")
_DISK_CACHE_VERSION = "asset-v1"


def load_file(
    path: Path,
    mtl: Path | None,
    display: str,
    transform: np.ndarray | None = None,
    texture_dir: Path | None = None,
    name: str | None = None,
    category: str | None = None,
) -> Asset:
    """Parsed, normalised file asset; re-parsed only when the mesh or its .mtl changes on disk.

    ``transform`` (4x4) is applied before normalising (ShapeNet's y-up to z-up); ``texture_dir`` is
    searched for a texture the .mtl names but does not hold (GSO keeps them in materials/textures).
    """
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise AssetError(f"{display}: unsupported mesh format {path.suffix!r} (expected {', '.join(MESH_SUFFIXES)})")
    oriented = None if transform is None else np.asarray(transform, dtype=np.float64).tobytes()
    key = ("file", path.resolve(), mtl.resolve() if mtl is not None else None, oriented, texture_dir, name, category)

    def make() -> tuple[Asset, list[Path]]:
        asset, deps = _parse_file(key[1], key[2], display, transform, texture_dir)
        if name is not None:
            asset = dataclasses.replace(asset, name=name, category=category or name)
        return asset, deps

    return CACHE.get(key, make)


def _parse_file(
    path: Path, mtl: Path | None, display: str, transform: np.ndarray | None = None, texture_dir: Path | None = None
) -> tuple[Asset, list[Path]]:
    deps = [path]
    color = texture = None
    if path.suffix.lower() == ".obj":
        color, texture, used = obj_material(path, mtl, display, texture_dir)
        deps += [used] if used else []
    try:
        parts = [path.read_bytes()] + [p.read_bytes() for p in deps[1:] if p.is_file()]
    except OSError as exc:
        raise AssetError(f"{display}: cannot read: {one_line(exc)}") from None
    key = content_key(_DISK_CACHE_VERSION, *parts, b"" if transform is None else np.asarray(transform, float).tobytes())
    folder = cache_dir("assets")
    entry = folder / f"{key}.npz" if folder is not None else None
    arrays = _read_cache_entry(entry) if entry is not None else None
    if arrays is None:
        arrays = _process(path, display, transform)
        if entry is not None:
            buf = io.BytesIO()
            np.savez(buf, **{k: v for k, v in arrays.items() if v is not None})
            write_atomic(entry, buf.getvalue())
    for message in arrays["warnings"]:
        warnings.warn(str(message), stacklevel=6)  # the caller of load_file's caller, past the cache
    meta = json.loads(str(arrays["meta"]))
    visual = trimesh.visual.TextureVisuals(uv=arrays["uv"]) if arrays.get("uv") is not None else None
    mesh = trimesh.Trimesh(
        arrays["vertices"], arrays["faces"], vertex_normals=arrays["vertex_normals"], visual=visual, process=False
    )
    return Asset(path.stem, path.stem, mesh, color, texture, meta["smooth"], meta["collision_ok"]), deps


def _read_cache_entry(entry: Path) -> dict | None:
    if not entry.is_file():
        return None
    try:
        with np.load(entry, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
        out.setdefault("uv", None)
        return out if {"vertices", "faces", "vertex_normals", "meta", "warnings"} <= out.keys() else None
    except (OSError, ValueError, KeyError):  # a damaged entry is just a miss
        return None


def _process(path: Path, display: str, transform: np.ndarray | None) -> dict:
    """Parse, orient, normalise and validate a mesh file; the arrays the disk cache stores."""
    try:
        mesh = trimesh.load_mesh(path)
    except Exception as exc:  # trimesh raises anything from ValueError to IndexError on bad input
        raise AssetError(f"{display}: cannot read mesh: {one_line(exc)}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise AssetError(f"{display}: empty mesh (no faces)")
    if transform is not None:
        mesh.apply_transform(transform)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mesh = normalise(mesh, 1.0, display)
        collision_ok = validate(mesh, display)
    uv = getattr(mesh.visual, "uv", None)
    return {
        "vertices": np.asarray(mesh.vertices, dtype=np.float64),
        "faces": np.asarray(mesh.faces, dtype=np.int64),
        "vertex_normals": np.asarray(mesh.vertex_normals, dtype=np.float64),
        "uv": None if uv is None or len(uv) != len(mesh.vertices) else np.asarray(uv, dtype=np.float64),
        "meta": np.str_(json.dumps({"smooth": _looks_smooth(mesh), "collision_ok": collision_ok})),
        "warnings": np.array([str(w.message) for w in caught], dtype=np.str_),
    }


def _looks_smooth(mesh: trimesh.Trimesh) -> bool:
    """Scanned/organic meshes have few creases; CAD-like ones (cubes, nuts) many."""
    angles = mesh.face_adjacency_angles
    return bool(len(angles)) and float(np.mean(angles > np.radians(30.0))) < 0.1
