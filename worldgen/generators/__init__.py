"""Scene generators: pure functions of (spec, scene index) -> Scene.

Each generator is a module that satisfies :class:`Generator`: ``generate(spec, index) -> Scene`` and
``class_names(spec) -> list[str]`` (the dataset-wide semantic class table). :data:`GENERATORS` maps
``generator.kind`` to it; adding a generator is one module and one entry there (and its spec table).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from ..scene import Scene
from ..spec import Spec
from .common import mount_rig


class Generator(Protocol):
    """What the pipeline needs from a generator (a module with these two functions)."""

    def generate(self, spec: Spec, index: int) -> Scene:
        """Scene ``index`` of the dataset, before the ``[[sensors]]`` rig is mounted."""
        ...

    def class_names(self, spec: Spec) -> list[str]:
        """The semantic class table every scene of the dataset shares (index = class id)."""
        ...


# Each generator is imported when a spec asks for it: a process that renders piles never pays for the city's
# map libraries (pyproj and osmium take about a second to import).
def _pile() -> Generator:
    from . import pile

    return pile


def _city() -> Generator:
    from . import city

    return city


def _fragmentation() -> Generator:
    from . import fragmentation

    return fragmentation


def _gap() -> Generator:
    from . import gap

    return gap


def _forest() -> Generator:
    from . import forest

    return forest


def _dodge() -> Generator:
    from . import dodge

    return dodge


# generator.kind -> the generator (imported on first use)
GENERATORS: dict[str, Callable[[], Generator]] = {
    "pile": _pile,
    "city": _city,
    "fragmentation": _fragmentation,
    "gap": _gap,
    "forest": _forest,
    "dodge": _dodge,
}


def generator(spec: Spec) -> Generator:
    """The generator ``generator.kind`` names."""
    return GENERATORS[spec.generator.kind]()


def generate_scene(spec: Spec, index: int) -> Scene:
    """Scene ``index`` of the dataset; bit-identical wherever and whenever it is called."""
    if not 0 <= index < spec.dataset.scenes:
        raise IndexError(f"scene {index} out of range (dataset has {spec.dataset.scenes})")
    return mount_rig(spec, generator(spec).generate(spec, index))  # [[sensors]] cameras on the trajectory


def class_names(spec: Spec) -> list[str]:
    return generator(spec).class_names(spec)
