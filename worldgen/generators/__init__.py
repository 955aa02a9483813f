"""Scene generators: pure functions of (spec, scene index) -> Scene.

Each generator module provides ``generate(spec, index) -> Scene`` and
``class_names(spec) -> list[str]`` (the dataset-wide semantic class table).
"""

from __future__ import annotations

from importlib import import_module

from ..scene import Scene
from ..spec import Spec

GENERATORS = {"pile": "worldgen.generators.pile", "city": "worldgen.generators.city",
              "fragmentation": "worldgen.generators.fragmentation", "gap": "worldgen.generators.gap",
              "forest": "worldgen.generators.forest", "dodge": "worldgen.generators.dodge"}


def _module(spec: Spec):
    return import_module(GENERATORS[spec.generator.kind])


def generate_scene(spec: Spec, index: int) -> Scene:
    """Scene ``index`` of the dataset; bit-identical wherever and whenever it is called."""
    if not 0 <= index < spec.dataset.scenes:
        raise IndexError(f"scene {index} out of range (dataset has {spec.dataset.scenes})")
    from .common import mount_rig

    return mount_rig(spec, _module(spec).generate(spec, index))  # [[sensors]] cameras on the trajectory


def class_names(spec: Spec) -> list[str]:
    return _module(spec).class_names(spec)
