"""Mesh sources (primitives, pyvista examples, files, asset lists), normalised to a common frame.

Every asset comes out centred at its centre of mass and scaled so its longest bounding-box side
is 1 m: generators then pick sizes without knowing where a model came from, and physics can put
the inertial frame at the mesh origin. Parsed files are cached per (path, mtime), so scenes that
reuse a model pay for parsing once per process.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import shlex
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

PRIMITIVES = ("cube", "sphere", "cylinder", "cone", "capsule", "torus")
PYVISTA_MESHES = ("airplane", "ant", "nut")
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb")
_CURVED = {"sphere", "cylinder", "cone", "capsule", "torus"}


class AssetError(ValueError):
    """A bad asset source; the one-line message names the file (and line, for list files)."""


@dataclass
class Asset:
    name: str  # e.g. "cube", "ant", "mug" (file stem for files)
    category: str  # semantic class name
    mesh: trimesh.Trimesh  # normalised: centred at its centre of mass, longest extent 1 m
    base_color: tuple[float, float, float] | None  # .mtl diffuse (Kd), if any
    texture: str | None  # absolute path of the .mtl map_Kd image, if any
    smooth: bool  # shade with interpolated normals (curved primitives, scanned meshes)

    def copy(self) -> Asset:
        return dataclasses.replace(self, mesh=self.mesh.copy())


def normalise(mesh: trimesh.Trimesh, size: float, name: str = "mesh") -> trimesh.Trimesh:
    """Copy of ``mesh`` (metres) centred at its centre of mass, longest AABB extent == ``size``.

    Non-watertight meshes have no defined volume, so their convex hull's centre of mass is used
    (collision uses the hull anyway) and a warning is emitted.
    """
    if not (np.isfinite(size) and size > 0):
        raise AssetError(f"{name}: size must be a positive number, got {size!r}")
    out = mesh.copy()
    if len(out.faces) == 0 or len(out.vertices) == 0:
        raise AssetError(f"{name}: mesh has no faces")
    if not np.isfinite(out.vertices).all():
        raise AssetError(f"{name}: mesh has non-finite vertices")
    extent = float(out.extents.max())
    if not extent > 0 or not out.area > 1e-12 * extent**2:
        raise AssetError(f"{name}: degenerate mesh (zero area)")
    geo = out.copy()  # UV/normal seams split vertices; merge them so watertightness is geometric
    geo.merge_vertices(merge_tex=True, merge_norm=True)
    if geo.is_watertight and abs(geo.volume) > 1e-12 * extent**3:
        com = geo.center_mass
    else:
        if not geo.is_watertight:
            warnings.warn(f"{name}: mesh is not watertight; using its convex hull's centre of mass", stacklevel=2)
        try:
            hull = geo.convex_hull
        except Exception as exc:  # qhull fails on flat/collinear input
            raise AssetError(f"{name}: degenerate mesh (zero volume): {_one_line(exc)}") from None
        if not abs(hull.volume) > 1e-12 * extent**3:
            raise AssetError(f"{name}: degenerate mesh (zero volume)")
        com = hull.center_mass
    out.apply_translation(-np.asarray(com))
    out.apply_scale(size / extent)
    return out


def load_source(source: str, base_dir: Path) -> list[Asset]:
    """Assets named by ``source``: ``primitive:NAME``, ``pyvista:NAME``, ``list:PATH`` or a mesh path."""
    base_dir = Path(base_dir)
    prefix, sep, rest = source.partition(":")
    if sep and len(prefix) > 1:  # a one-letter prefix is a Windows drive, i.e. a path
        if prefix == "primitive":
            return [_primitive(rest).copy()]
        if prefix == "pyvista":
            return [_pyvista(rest).copy()]
        if prefix == "list":
            return _load_list(rest, base_dir)
        raise AssetError(f"unknown asset source prefix {prefix!r} in {source!r} (expected primitive:, pyvista:, list: or a mesh path)")
    path = base_dir / source
    if not path.is_file():
        raise AssetError(f"no such file: {source}")
    return [_load_file(path, None, source)]


# -- sources ---------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _primitive(name: str) -> Asset:
    c = trimesh.creation
    makers = {
        "cube": lambda: c.box(extents=(1.0, 1.0, 1.0)),
        "sphere": lambda: c.icosphere(subdivisions=3, radius=0.5),
        "cylinder": lambda: c.cylinder(radius=0.5, height=1.0, sections=32),
        "cone": lambda: c.cone(radius=0.5, height=1.0, sections=32),
        "capsule": lambda: c.capsule(height=0.5, radius=0.25, count=[32, 32]),
        "torus": lambda: c.torus(major_radius=0.35, minor_radius=0.15),
    }
    if name not in makers:
        raise AssetError(f"unknown primitive {name!r} (expected one of: {', '.join(PRIMITIVES)})")
    mesh = normalise(makers[name](), 1.0, name)
    return Asset(name, name, mesh, None, None, name in _CURVED)


def _pyvista(name: str) -> Asset:
    if name not in PYVISTA_MESHES:
        raise AssetError(f"unknown pyvista mesh {name!r} (expected one of: {', '.join(PYVISTA_MESHES)})")
    spec = importlib.util.find_spec("pyvista")  # locate without importing: pyvista pulls in VTK
    if spec is None or not spec.submodule_search_locations:
        raise AssetError(f"pyvista:{name}: pyvista is not installed")
    path = Path(spec.submodule_search_locations[0]) / "examples" / f"{name}.ply"
    if not path.is_file():
        raise AssetError(f"pyvista:{name}: no such file: {path}")
    return _load_file(path, None, f"pyvista:{name}")


def _load_list(rel: str, base_dir: Path) -> list[Asset]:
    """Original WorldGen asset list: ``model.obj [model.mtl]`` per line, relative to the list file."""
    path = base_dir / rel
    if not path.is_file():
        raise AssetError(f"no such file: {rel}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AssetError(f"{rel}: cannot read: {_one_line(exc)}") from None
    assets = []
    for lineno, line in enumerate(text.splitlines(), 1):
        where = f"{rel}:{lineno}"
        try:
            tokens = shlex.split(line, comments=True)
        except ValueError as exc:
            raise AssetError(f"{where}: {exc}") from None
        if not tokens:
            continue
        if len(tokens) > 2:
            raise AssetError(f"{where}: expected 'model.obj [model.mtl]', got {len(tokens)} fields")
        mesh_path = path.parent / tokens[0]
        if not mesh_path.is_file():
            raise AssetError(f"{where}: no such file: {tokens[0]}")
        mtl = None
        if len(tokens) == 2:
            mtl = path.parent / tokens[1]
            if not mtl.is_file():
                raise AssetError(f"{where}: no such file: {tokens[1]}")
        try:
            assets.append(_load_file(mesh_path, mtl, tokens[0]))
        except AssetError as exc:
            raise AssetError(f"{where}: {exc}") from None
    if not assets:
        raise AssetError(f"{rel}: asset list is empty")
    return assets


_FILE_CACHE: dict[tuple, tuple[tuple, Asset]] = {}  # (path, explicit mtl) -> (file mtimes, asset)
_FILE_CACHE_SIZE = 256


def _load_file(path: Path, mtl: Path | None, display: str) -> Asset:
    """Parsed, normalised file asset; re-parsed only when the mesh or its .mtl changes on disk."""
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise AssetError(f"{display}: unsupported mesh format {path.suffix!r} (expected {', '.join(MESH_SUFFIXES)})")
    key = (path.resolve(), mtl.resolve() if mtl is not None else None)
    hit = _FILE_CACHE.get(key)
    if hit is None or _stamp(p for p, _ in hit[0]) != hit[0]:
        asset, deps = _parse_file(key[0], key[1], display)
        if len(_FILE_CACHE) >= _FILE_CACHE_SIZE:
            _FILE_CACHE.pop(next(iter(_FILE_CACHE)))
        hit = _FILE_CACHE[key] = (_stamp(deps), asset)
    return hit[1].copy()


def _stamp(paths) -> tuple:
    """((path, mtime_ns or None if missing), ...): the cache is valid while this is unchanged."""
    return tuple((p, p.stat().st_mtime_ns if p.is_file() else None) for p in paths)


def _parse_file(path: Path, mtl: Path | None, display: str) -> tuple[Asset, list[Path]]:
    try:
        mesh = trimesh.load_mesh(path)
    except Exception as exc:  # trimesh raises anything from ValueError to IndexError on bad input
        raise AssetError(f"{display}: cannot read mesh: {_one_line(exc)}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise AssetError(f"{display}: empty mesh (no faces)")
    deps = [path]
    color = texture = None
    if path.suffix.lower() == ".obj":
        color, texture, used = _obj_material(path, mtl, display)
        deps += [used] if used else []
    mesh = normalise(mesh, 1.0, display)
    return Asset(path.stem, path.stem, mesh, color, texture, _looks_smooth(mesh)), deps


# -- helpers ---------------------------------------------------------------------------------


def _obj_material(obj: Path, mtl: Path | None, display: str):
    """(Kd, map_Kd, .mtl path) of the material the .obj uses first, from ``mtl`` or its own ``mtllib``."""
    wanted = None
    lib = None
    with open(obj, encoding="utf-8", errors="replace") as f:
        for line in f:
            key, _, value = line.strip().partition(" ")
            if key == "mtllib" and lib is None:
                lib = value.strip()
            elif key == "usemtl" and wanted is None:
                wanted = value.strip()
            if lib is not None and wanted is not None:
                break
    if mtl is None:
        if lib is None:
            return None, None, None
        mtl = obj.parent / lib
        if not mtl.is_file():
            warnings.warn(f"{display}: material library {lib!r} not found; no material", stacklevel=3)
            return None, None, mtl
    materials: dict[str, dict] = {}
    current = None
    with open(mtl, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            tokens = line.split("#", 1)[0].split()
            if not tokens:
                continue
            if tokens[0] == "newmtl":
                current = materials.setdefault(" ".join(tokens[1:]), {})
            elif current is not None and tokens[0] == "Kd":
                try:
                    rgb = tuple(float(t) for t in tokens[1:4])
                except ValueError:
                    rgb = ()
                if len(rgb) != 3:
                    raise AssetError(f"{mtl.name}:{lineno}: Kd needs three numbers")
                current["Kd"] = rgb
            elif current is not None and tokens[0] == "map_Kd" and len(tokens) > 1:
                current["map_Kd"] = tokens[-1]  # options (-s, -o ...) precede the file name
    if not materials:
        return None, None, mtl
    material = materials.get(wanted) if wanted in materials else next(iter(materials.values()))
    texture = None
    if "map_Kd" in material:
        image = (mtl.parent / material["map_Kd"]).resolve()
        if image.is_file():
            texture = str(image)
        else:
            warnings.warn(f"{display}: texture {material['map_Kd']!r} not found; ignoring it", stacklevel=3)
    return material.get("Kd"), texture, mtl


def _looks_smooth(mesh: trimesh.Trimesh) -> bool:
    """Scanned/organic meshes have few creases; CAD-like ones (cubes, nuts) many."""
    angles = mesh.face_adjacency_angles
    return bool(len(angles)) and float(np.mean(angles > np.radians(30.0))) < 0.1


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())
