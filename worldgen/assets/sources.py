"""The asset source forms (``primitive:``, ``pyvista:``, ``library:``, ``list:``, ``shapenet:``, ``gso:``, a path)."""

from __future__ import annotations

import functools
import importlib.util
import shlex
import warnings
from pathlib import Path

import trimesh

from .datasets import gso, shapenet
from .files import load_file
from .memory import CACHE
from .model import Asset, AssetError, AssetRef, normalise, one_line

PRIMITIVES = ("cube", "sphere", "cylinder", "cone", "capsule", "torus")
PYVISTA_MESHES = ("airplane", "ant", "nut")
_CURVED = {"sphere", "cylinder", "cone", "capsule", "torus"}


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
            return shapenet(base_dir / rest, source)
        if prefix == "gso":
            return gso(base_dir / rest, source)
        raise AssetError(
            f"unknown asset source prefix {prefix!r} in {source!r} (expected primitive:, pyvista:, "
            f"library:, shapenet:, gso:, list: or a mesh path)"
        )
    path = base_dir / source
    if not path.is_file():
        raise AssetError(f"no such file: {source}")
    a = load_file(path, None, source)
    return [AssetRef(a.name, a.category, a.copy)]


def check_source(source: str, base_dir: Path) -> int:
    """Fail early on a bad source: list it and load its first asset (all of them for small sources)."""
    refs = list_source(source, base_dir)
    refs[0].load()
    return len(refs)


def _primitive(name: str) -> Asset:
    if name not in _PRIMITIVE_MAKERS:
        raise AssetError(f"unknown primitive {name!r} (expected one of: {', '.join(PRIMITIVES)})")

    def make() -> tuple[Asset, list]:
        mesh = normalise(_PRIMITIVE_MAKERS[name](), 1.0, name)
        return Asset(name, name, mesh, None, None, name in _CURVED), []

    return CACHE.get(("primitive", name), make)


_PRIMITIVE_MAKERS = {
    "cube": lambda: trimesh.creation.box(extents=(1.0, 1.0, 1.0)),
    "sphere": lambda: trimesh.creation.icosphere(subdivisions=3, radius=0.5),
    "cylinder": lambda: trimesh.creation.cylinder(radius=0.5, height=1.0, sections=32),
    "cone": lambda: trimesh.creation.cone(radius=0.5, height=1.0, sections=32),
    "capsule": lambda: trimesh.creation.capsule(height=0.5, radius=0.25, count=[32, 32]),
    "torus": lambda: trimesh.creation.torus(major_radius=0.35, minor_radius=0.15),
}


def _library(rest: str) -> list[AssetRef]:
    from .. import asset_library as lib  # manifold3d, imported only when a library source is named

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
    from .. import asset_library as lib

    def make() -> tuple[Asset, list]:
        mesh, color = lib.make(family, k)
        name = f"{family}_{k}"
        return Asset(name, family, normalise(mesh, 1.0, f"library:{name}"), color, None, family in lib.SMOOTH), []

    return CACHE.get(("library", family, k), make)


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
        return load_file(path, None, f"pyvista:{name}")


def _load_list(rel: str, base_dir: Path) -> list[Asset]:
    """Original WorldGen asset list: ``model.obj [model.mtl]`` per line, relative to the list file."""
    path = base_dir / rel
    if not path.is_file():
        raise AssetError(f"no such file: {rel}")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AssetError(f"{rel}: cannot read: {one_line(exc)}") from None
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
            assets.append(load_file(mesh_path, mtl, tokens[0]))
        except AssetError as exc:
            raise AssetError(f"{where}: {exc}") from None
    if not assets:
        raise AssetError(f"{rel}: asset list is empty")
    return assets
