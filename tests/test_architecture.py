"""The layering of docs/ARCHITECTURE.md, enforced: every import of every module (top-level and inside
functions, found with ast) must be one its layer may make. A module in no layer fails too, so a new
module is placed in the document and here in the same commit."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# source folder -> import package (pyproject's package-dir)
PACKAGES = {
    "worldgen": "worldgen",
    "renderers": "worldgen.renderers",
    "cli": "worldgen.cli",
    "consumers/tinydepth": "tinydepth",
    "consumers/deploy": "mavdeploy",
    "consumers/ajna": "ajna",
    "consumers/nudgeseg": "nudgeseg",
    "consumers/flybench": "flybench",
    "consumers/trainkit": "trainkit",
}
CONSUMERS = ["mavdeploy", "trainkit", "tinydepth", "ajna", "nudgeseg", "flybench"]  # each may import those before it

# layer -> module prefixes (a prefix covers its submodules)
LAYERS: dict[str, list[str]] = {
    "base": [
        "worldgen.strict",
        "worldgen.randomness",
        "worldgen.transforms",
        "worldgen.camera_models",
        "worldgen.exr",
        "worldgen.buffers",
        "worldgen.cache",
        "worldgen.storage",
    ],
    "spec": ["worldgen.spec"],
    "model": ["worldgen.scene", "worldgen.format", "worldgen.index", "worldgen.data"],
    "world": [
        "worldgen.assets",
        "worldgen.asset_library",
        "worldgen.physics",
        "worldgen.forcefields",
        "worldgen.fracture",
        "worldgen.textures",
        "worldgen.collision",
        "worldgen.trajectory",
        "worldgen.tasks",
    ],
    "renderers": ["worldgen.renderers"],
    "sensors": ["worldgen.sensors"],
    "generators": ["worldgen.generators"],
    "pipeline": ["worldgen.pipeline", "worldgen.validate"],
    "writer": ["worldgen.writer"],
    "apps": [
        "worldgen.jobs",
        "worldgen.upgrade",
        "worldgen.preview",
        "worldgen.view",
        "worldgen.export",
        "worldgen.interactive",
        "worldgen.interactive_shards",
        "worldgen.testing",
        "worldgen.cli",
    ],
    **{c: [c] for c in CONSUMERS},
}
CORE = ["base", "spec", "model", "world", "renderers", "sensors", "generators", "pipeline", "writer", "apps"]
CONSUMER_API = ["worldgen.data", "worldgen.format", "worldgen.pipeline", "worldgen.interactive", "worldgen.preview"]
# layer -> what it may import: layer names, or module prefixes (for a part of a layer)
ALLOWED: dict[str, list[str]] = {
    "base": ["base"],
    "spec": ["base", "spec"],
    "model": ["base", "model"],
    "world": ["base", "spec", "model", "world"],
    "renderers": ["base", "spec", "model", "renderers"],
    "sensors": ["base", "spec", "model", "world", "sensors"],
    "generators": ["base", "spec", "model", "world", "generators", "worldgen.sensors.rig"],
    "pipeline": ["base", "spec", "model", "world", "renderers", "sensors", "generators", "pipeline"],
    "writer": ["base", "spec", "model", "pipeline", "writer"],
    "apps": CORE,
    "mavdeploy": ["mavdeploy"],
    "trainkit": ["trainkit"],  # torch-only helpers the training consumers share: nothing of worldgen
    "tinydepth": ["tinydepth", "trainkit", *CONSUMER_API],
    "ajna": ["ajna", "tinydepth", "trainkit", *CONSUMER_API],
    "nudgeseg": ["nudgeseg", "ajna", "tinydepth", "trainkit", *CONSUMER_API],
    # the closed loop flies vehicles through generated scenes and publishes episodes as shards (ARCHITECTURE.md)
    "flybench": [
        "flybench",
        "mavdeploy",
        "trainkit",
        "tinydepth",
        "ajna",
        *CONSUMER_API,
        "worldgen.spec",
        "worldgen.validate",
        "worldgen.scene",
        "worldgen.randomness",
        "worldgen.collision",
        "worldgen.tasks.masks",
        "worldgen.renderers",
        "worldgen.sensors.tof",
        "worldgen.writer",
    ],
}
OURS = ("worldgen", *CONSUMERS)


def modules() -> dict[str, Path]:
    """Import name -> file of every module we ship (tests and bench scripts excluded)."""
    out = {}
    for folder, package in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder)
            if "tests" in rel.parts or any(p.startswith(".") for p in rel.parts):
                continue
            parts = [package, *rel.with_suffix("").parts]
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports(name: str, source: str, is_package: bool, known: set[str]) -> set[str]:
    """The modules of ours that ``source`` (module ``name``) imports, anywhere in it."""
    here = name if is_package else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            found |= {f"{base}.{a.name}" for a in node.names} | {base}
    resolved = set()
    for target in found:
        if target.split(".")[0] not in OURS:
            continue
        while target not in known and "." in target:  # `from .x import name`: name is not a module
            target = target.rpartition(".")[0]
        resolved.add(target)
    return resolved - {name}


def layer_of(module: str) -> str | None:
    best = None
    for layer, prefixes in LAYERS.items():
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > len(best[1])):
                best = (layer, p)
    return best[0] if best else None


def allowed(layer: str, target: str) -> bool:
    if target == "worldgen":  # the package itself: __version__ only
        return layer in CORE
    for rule in ALLOWED[layer]:
        if rule in LAYERS and layer_of(target) == rule:
            return True
        if rule not in LAYERS and (target == rule or target.startswith(rule + ".")):
            return True
    return False


def violations(sources: dict[str, tuple[str, bool]], known: set[str]) -> list[str]:
    """``module imports target (layer a may not import layer b)`` for every forbidden import."""
    out = []
    for name, (source, is_package) in sorted(sources.items()):
        layer = layer_of(name)
        if layer is None:
            if name != "worldgen":
                out.append(f"{name}: in no layer of docs/ARCHITECTURE.md")
            continue
        for target in sorted(imports(name, source, is_package, known)):
            if not allowed(layer, target):
                out.append(f"{name} imports {target} ({layer} may not import {layer_of(target)})")
    return out


def _sources() -> tuple[dict[str, tuple[str, bool]], set[str]]:
    mods = modules()
    return {n: (p.read_text(), p.name == "__init__.py") for n, p in mods.items()}, set(mods)


def test_every_import_follows_the_layers():
    sources, known = _sources()
    assert violations(sources, known) == []


def test_the_check_catches_an_upward_import():
    """The checker itself: each of these imports breaks a rule of the document."""
    sources, known = _sources()
    bad = {
        "worldgen.renderers.raycast": "from ..generators import generate_scene\n",
        "worldgen.writer": "from .renderers import make_renderer\n",
        "worldgen.spec.loading": "def f():\n    from ..assets import check_source\n",
        "worldgen.scene": "import tinydepth.data\n",
        "tinydepth.data": "from worldgen.generators import generate_scene\n",
        "mavdeploy.cli": "import worldgen.format\n",
        "tinydepth.model": "from ajna import model\n",
    }
    for name, source in bad.items():
        found = violations({name: (source, False)}, known)
        assert found and all(f.startswith(f"{name} imports ") for f in found), (name, found)
    assert violations({"worldgen.newthing": ("", False)}, known) == [
        "worldgen.newthing: in no layer of docs/ARCHITECTURE.md"
    ]


def test_every_generator_and_renderer_kind_is_registered():
    from typing import get_args

    from worldgen.generators import GENERATORS
    from worldgen.renderers import RENDERERS
    from worldgen.spec import GeneratorSpec, RenderSpec

    assert set(GENERATORS) == set(get_args(GeneratorSpec.model_fields["kind"].annotation))
    assert set(RENDERERS) == set(get_args(RenderSpec.model_fields["renderer"].annotation))
