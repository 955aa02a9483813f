"""Mesh sources, normalised to a common frame.

Sources: ``primitive:NAME``, ``pyvista:NAME`` (the meshes pyvista bundles), ``library:FAMILY[:N]``
(procedural families, :mod:`worldgen.asset_library`), ``list:PATH`` (the original WorldGen asset
list), a mesh path, and local copies of two public datasets in their own layouts:
``shapenet:ROOT[/SYNSET[/MODEL]]`` (ShapeNetCore.v2: ``ROOT/SYNSET/MODEL/models/model_normalized.obj``,
class from ``ROOT/taxonomy.json`` when present) and ``gso:ROOT[/NAME]`` (Google Scanned Objects:
``ROOT/NAME/meshes/model.obj`` with ``ROOT/NAME/materials/textures/``).

Every asset comes out centred at its centre of mass and scaled so its longest bounding-box side
is 1 m (ShapeNet's y-up models are turned z-up first): generators then pick sizes without knowing
where a model came from, and physics can put the inertial frame at the mesh origin. Parsed files
are cached per (path, mtime) in the process and, after first processing, on disk under
``$WORLDGEN_CACHE/assets`` keyed by the content hash of the mesh and its material, so a dataset
of thousands of models is parsed once per machine. :func:`list_source` names a source's assets
without loading them; generators load only the ones a scene uses.

Meshes that are not closed 2-manifolds (open boundaries, non-manifold edges, degenerate faces)
are still usable for rendering; they get a warning and ``Asset.collision_ok = False``, and
generators then give them a convex-hull collision shape.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import io
import json
import re
import shlex
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from .cache import cache_dir, content_key, write_atomic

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
    collision_ok: bool = True  # closed 2-manifold: exact-mesh / decomposed collision allowed

    def copy(self) -> Asset:
        return dataclasses.replace(self, mesh=self.mesh.copy())


@dataclass
class AssetRef:
    """An asset known by name and class before it is loaded (dataset sources hold thousands)."""

    name: str
    category: str
    loader: Callable[[], Asset]

    def load(self) -> Asset:
        return self.loader()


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
    """Every asset named by ``source`` (see the module docstring for the forms), loaded."""
    return [ref.load() for ref in list_source(source, base_dir)]


def list_source(source: str, base_dir: Path) -> list[AssetRef]:
    """The assets named by ``source``, in a fixed order; dataset models are loaded only on ``load()``."""
    base_dir = Path(base_dir)
    prefix, sep, rest = source.partition(":")
    if sep and len(prefix) > 1:  # a one-letter prefix is a Windows drive, i.e. a path
        if prefix == "primitive":
            a = _primitive(rest)
            return [AssetRef(a.name, a.category, a.copy)]
        if prefix == "pyvista":
            a = _pyvista(rest)
            return [AssetRef(a.name, a.category, a.copy)]
        if prefix == "library":
            return _library(rest)
        if prefix == "list":
            return [AssetRef(a.name, a.category, a.copy) for a in _load_list(rest, base_dir)]
        if prefix == "shapenet":
            return _shapenet(base_dir / rest, source)
        if prefix == "gso":
            return _gso(base_dir / rest, source)
        raise AssetError(f"unknown asset source prefix {prefix!r} in {source!r} (expected primitive:, pyvista:, "
                         f"library:, shapenet:, gso:, list: or a mesh path)")
    path = base_dir / source
    if not path.is_file():
        raise AssetError(f"no such file: {source}")
    a = _load_file(path, None, source)
    return [AssetRef(a.name, a.category, a.copy)]


def check_source(source: str, base_dir: Path) -> int:
    """Fail early on a bad source: list it and load its first asset (all of them for small sources)."""
    refs = list_source(source, base_dir)
    refs[0].load()
    return len(refs)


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


def _library(rest: str) -> list[AssetRef]:
    from . import asset_library as lib

    family, _, count = rest.partition(":")
    if family not in lib.FAMILIES:
        raise AssetError(f"unknown library family {family!r} (expected one of: {', '.join(lib.FAMILIES)})")
    n = lib.DEFAULT_VARIANTS
    if count:
        if not count.isdigit() or not 1 <= int(count) <= lib.MAX_VARIANTS:
            raise AssetError(f"library:{rest}: variant count must be an integer in 1..{lib.MAX_VARIANTS}")
        n = int(count)
    return [AssetRef(f"{family}_{k}", family, functools.partial(_library_variant, family, k)) for k in range(n)]


def _library_variant(family: str, k: int) -> Asset:
    return _library_cached(family, k).copy()


@functools.lru_cache(maxsize=256)
def _library_cached(family: str, k: int) -> Asset:
    from . import asset_library as lib

    mesh, color = lib.make(family, k)
    name = f"{family}_{k}"
    return Asset(name, family, normalise(mesh, 1.0, f"library:{name}"), color, None, family in lib.SMOOTH)


SHAPENET_MODEL = Path("models") / "model_normalized.obj"
GSO_MODEL = Path("meshes") / "model.obj"
_Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # +90 deg about x


def _shapenet(path: Path, source: str) -> list[AssetRef]:
    """ShapeNetCore.v2: ROOT/SYNSET/MODEL/models/model_normalized.obj; ``path`` is ROOT, a synset or a model."""
    if not path.is_dir():
        raise AssetError(f"{source}: no such directory: {path}")
    if (path / SHAPENET_MODEL).is_file():
        models, root = [path], path.parent.parent
    elif any((d / SHAPENET_MODEL).is_file() for d in _subdirs(path)):
        models, root = [d for d in _subdirs(path) if (d / SHAPENET_MODEL).is_file()], path.parent
    else:
        models = [m for s in _subdirs(path) for m in _subdirs(s) if (m / SHAPENET_MODEL).is_file()]
        root = path
    if not models:
        raise AssetError(f"{source}: no ShapeNetCore.v2 models (SYNSET/MODEL/{SHAPENET_MODEL.as_posix()}) under {path}")
    names = _shapenet_taxonomy(root)
    refs = []
    for m in models:
        synset = m.parent.name
        category = names.get(synset, synset)
        refs.append(AssetRef(f"{category}_{m.name}", category,
                             functools.partial(_load_file, m / SHAPENET_MODEL, None, f"shapenet:{synset}/{m.name}",
                                               _Y_UP_TO_Z_UP, None, f"{category}_{m.name}", category)))
    return refs


def _shapenet_taxonomy(root: Path) -> dict[str, str]:
    """synset id -> first name in ``taxonomy.json`` ("mug,coffee mug" -> "mug"), if the file is there."""
    path = root / "taxonomy.json"
    if not path.is_file():
        return {}
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
        return {e["synsetId"]: e["name"].split(",")[0].strip().replace(" ", "_") for e in entries}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise AssetError(f"{path}: not a ShapeNet taxonomy: {_one_line(exc)}") from None


def _gso(path: Path, source: str) -> list[AssetRef]:
    """Google Scanned Objects: ROOT/NAME/meshes/model.obj (+ materials/textures/); ``path`` is ROOT or one model."""
    if not path.is_dir():
        raise AssetError(f"{source}: no such directory: {path}")
    models = [path] if (path / GSO_MODEL).is_file() else [d for d in _subdirs(path) if (d / GSO_MODEL).is_file()]
    if not models:
        raise AssetError(f"{source}: no Google Scanned Objects models (NAME/{GSO_MODEL.as_posix()}) under {path}")
    refs = []
    for m in models:
        category = _gso_category(m) or m.name
        refs.append(AssetRef(m.name, category,
                             functools.partial(_load_file, m / GSO_MODEL, None, f"gso:{m.name}", None,
                                               m / "materials" / "textures", m.name, category)))
    return refs


def _gso_category(model: Path) -> str | None:
    """The first ``categories { first: "..." }`` of the model's metadata.pbtxt, if any."""
    meta = model / "metadata.pbtxt"
    if not meta.is_file():
        return None
    m = re.search(r'categories\s*\{\s*first:\s*"([^"]+)"', meta.read_text(encoding="utf-8", errors="replace"))
    return m.group(1).strip().replace(" ", "_") if m else None


def _subdirs(path: Path) -> list[Path]:
    return sorted(d for d in path.iterdir() if d.is_dir() and not d.name.startswith("."))


def _pyvista(name: str) -> Asset:
    if name not in PYVISTA_MESHES:
        raise AssetError(f"unknown pyvista mesh {name!r} (expected one of: {', '.join(PYVISTA_MESHES)})")
    spec = importlib.util.find_spec("pyvista")  # locate without importing: pyvista pulls in VTK
    if spec is None or not spec.submodule_search_locations:
        raise AssetError(f"pyvista:{name}: pyvista is not installed")
    path = Path(spec.submodule_search_locations[0]) / "examples" / f"{name}.ply"
    if not path.is_file():
        raise AssetError(f"pyvista:{name}: no such file: {path}")
    with warnings.catch_warnings():
        # The bundled airplane is an open surface: a known, shipped asset whose convex-hull fallback is
        # intended, so it should not warn on every render (user assets still do).
        warnings.simplefilter("ignore")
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


_FILE_CACHE: dict[tuple, tuple[tuple, Asset]] = {}  # (path, explicit mtl, ...) -> (file mtimes, asset)
_FILE_CACHE_SIZE = 256
_DISK_CACHE_VERSION = "asset-v1"


def _load_file(path: Path, mtl: Path | None, display: str, transform: np.ndarray | None = None,
               texture_dir: Path | None = None, name: str | None = None, category: str | None = None) -> Asset:
    """Parsed, normalised file asset; re-parsed only when the mesh or its .mtl changes on disk.

    ``transform`` (4x4) is applied before normalising (ShapeNet's y-up to z-up); ``texture_dir`` is
    searched for a texture the .mtl names but does not hold (GSO keeps them in materials/textures).
    """
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise AssetError(f"{display}: unsupported mesh format {path.suffix!r} (expected {', '.join(MESH_SUFFIXES)})")
    key = (path.resolve(), mtl.resolve() if mtl is not None else None,
           None if transform is None else np.asarray(transform, dtype=np.float64).tobytes(), texture_dir, name, category)
    hit = _FILE_CACHE.get(key)
    if hit is None or _stamp(p for p, _ in hit[0]) != hit[0]:
        asset, deps = _parse_file(key[0], key[1], display, transform, texture_dir)
        if name is not None:
            asset = dataclasses.replace(asset, name=name, category=category or name)
        if len(_FILE_CACHE) >= _FILE_CACHE_SIZE:
            _FILE_CACHE.pop(next(iter(_FILE_CACHE)))
        hit = _FILE_CACHE[key] = (_stamp(deps), asset)
    return hit[1].copy()


def _stamp(paths) -> tuple:
    """((path, mtime_ns or None if missing), ...): the cache is valid while this is unchanged."""
    return tuple((p, p.stat().st_mtime_ns if p.is_file() else None) for p in paths)


def _parse_file(path: Path, mtl: Path | None, display: str, transform: np.ndarray | None = None,
                texture_dir: Path | None = None) -> tuple[Asset, list[Path]]:
    deps = [path]
    color = texture = None
    if path.suffix.lower() == ".obj":
        color, texture, used = _obj_material(path, mtl, display, texture_dir)
        deps += [used] if used else []
    try:
        parts = [path.read_bytes()] + [p.read_bytes() for p in deps[1:] if p.is_file()]
    except OSError as exc:
        raise AssetError(f"{display}: cannot read: {_one_line(exc)}") from None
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
        warnings.warn(str(message), stacklevel=4)
    meta = json.loads(str(arrays["meta"]))
    visual = trimesh.visual.TextureVisuals(uv=arrays["uv"]) if arrays.get("uv") is not None else None
    mesh = trimesh.Trimesh(arrays["vertices"], arrays["faces"], vertex_normals=arrays["vertex_normals"],
                           visual=visual, process=False)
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
        raise AssetError(f"{display}: cannot read mesh: {_one_line(exc)}") from None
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


def validate(mesh: trimesh.Trimesh, name: str = "mesh") -> bool:
    """True for a closed 2-manifold without degenerate faces; otherwise warn that collision uses the convex hull."""
    geo = mesh.copy()
    geo.merge_vertices(merge_tex=True, merge_norm=True)
    _, counts = np.unique(geo.edges_sorted, axis=0, return_counts=True)
    open_edges, nonmanifold = int((counts == 1).sum()), int((counts > 2).sum())
    degenerate = int((geo.area_faces <= 1e-14 * float(geo.extents.max()) ** 2).sum())
    problems = [f"{n} {what}" for n, what in ((open_edges, "open edges"), (nonmanifold, "non-manifold edges"),
                                             (degenerate, "degenerate faces")) if n]
    if problems:
        warnings.warn(f"{name}: not a closed 2-manifold ({', '.join(problems)}); "
                      f"its collision shape falls back to the convex hull", stacklevel=2)
    return not problems


# -- helpers ---------------------------------------------------------------------------------


def _obj_material(obj: Path, mtl: Path | None, display: str, texture_dir: Path | None = None):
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
        if not image.is_file() and texture_dir is not None:
            image = (texture_dir / Path(material["map_Kd"]).name).resolve()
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
