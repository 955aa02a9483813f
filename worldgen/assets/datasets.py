"""Local copies of two public datasets, in their own layouts: ShapeNetCore.v2 and Google Scanned Objects."""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import numpy as np

from .files import load_file
from .model import AssetError, AssetRef, one_line

SHAPENET_MODEL = Path("models") / "model_normalized.obj"
GSO_MODEL = Path("meshes") / "model.obj"
_Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # +90 deg about x


def shapenet(path: Path, source: str) -> list[AssetRef]:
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
        refs.append(
            AssetRef(
                f"{category}_{m.name}",
                category,
                functools.partial(
                    load_file,
                    m / SHAPENET_MODEL,
                    None,
                    f"shapenet:{synset}/{m.name}",
                    _Y_UP_TO_Z_UP,
                    None,
                    f"{category}_{m.name}",
                    category,
                ),
            )
        )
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
        raise AssetError(f"{path}: not a ShapeNet taxonomy: {one_line(exc)}") from None


def gso(path: Path, source: str) -> list[AssetRef]:
    """Google Scanned Objects: ROOT/NAME/meshes/model.obj (+ materials/textures/); ``path`` is ROOT or one model."""
    if not path.is_dir():
        raise AssetError(f"{source}: no such directory: {path}")
    models = [path] if (path / GSO_MODEL).is_file() else [d for d in _subdirs(path) if (d / GSO_MODEL).is_file()]
    if not models:
        raise AssetError(f"{source}: no Google Scanned Objects models (NAME/{GSO_MODEL.as_posix()}) under {path}")
    refs = []
    for m in models:
        category = _gso_category(m) or m.name
        refs.append(
            AssetRef(
                m.name,
                category,
                functools.partial(
                    load_file,
                    m / GSO_MODEL,
                    None,
                    f"gso:{m.name}",
                    None,
                    m / "materials" / "textures",
                    m.name,
                    category,
                ),
            )
        )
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
