"""Scene generators: pure functions of (spec, scene index) -> Scene.

Each generator is a module that satisfies :class:`Generator`: ``generate(spec, index) -> Scene`` and
``class_names(spec) -> list[str]`` (the dataset-wide semantic class table). :data:`GENERATORS` maps
``generator.kind`` to it; adding a generator is one module and one line there (and its spec table).
"""

from __future__ import annotations

from typing import Protocol

from ..scene import Scene
from ..spec import Spec
from . import city, dodge, forest, fragmentation, gap, pile
from .common import mount_rig


class Generator(Protocol):
    """What the pipeline needs from a generator (a module with these two functions)."""

    def generate(self, spec: Spec, index: int) -> Scene:
        """Scene ``index`` of the dataset, before the ``[[sensors]]`` rig is mounted."""
        ...

    def class_names(self, spec: Spec) -> list[str]:
        """The semantic class table every scene of the dataset shares (index = class id)."""
        ...


# generator.kind -> the generator
GENERATORS: dict[str, Generator] = {"pile": pile, "city": city, "fragmentation": fragmentation, "gap": gap,
                                    "forest": forest, "dodge": dodge}


def generate_scene(spec: Spec, index: int) -> Scene:
    """Scene ``index`` of the dataset; bit-identical wherever and whenever it is called."""
    if not 0 <= index < spec.dataset.scenes:
        raise IndexError(f"scene {index} out of range (dataset has {spec.dataset.scenes})")
    return mount_rig(spec, GENERATORS[spec.generator.kind].generate(spec, index))  # [[sensors]] on the trajectory


def class_names(spec: Spec) -> list[str]:
    return GENERATORS[spec.generator.kind].class_names(spec)
