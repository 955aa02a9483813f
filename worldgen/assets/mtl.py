"""The material of an .obj: Kd and map_Kd of the first material it uses, from its .mtl."""

from __future__ import annotations

import warnings
from pathlib import Path

from .model import AssetError


def obj_material(obj: Path, mtl: Path | None, display: str, texture_dir: Path | None = None):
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
