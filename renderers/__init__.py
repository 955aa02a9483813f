"""Renderers turn a Scene into per-frame arrays; only the shard writer writes files.

A renderer is anything that satisfies :class:`Renderer`: a ``name`` and ``render(scene, camera_index,
modalities) -> list[dict]`` (one dict of arrays per frame; names, dtypes and conventions in
docs/FORMAT.md). Adding a backend is one module and one line in :data:`RENDERERS`; renderers share
code only through :mod:`.common` and never import generators, sensors or the writer.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from ..scene import Scene
from ..spec import Spec


class Renderer(Protocol):
    """What the pipeline, the sensors and the closed loop need from a renderer."""

    name: str  # any thread may call render(): Cycles runs bpy on its process's one Blender thread

    def render(self, scene: Scene, camera: int, modalities: set[str] | frozenset[str]) -> list[dict[str, np.ndarray]]:
        """One dict of arrays per frame of ``scene.cameras[camera]``, holding at least ``modalities``."""
        ...


def _raycast(spec: Spec) -> Renderer:
    from .raycast import RaycastRenderer

    return RaycastRenderer(boundary_depth_jump=spec.outputs.boundary_depth_jump, textures=spec.render.raycast.textures)


def _cycles(spec: Spec) -> Renderer:
    from .cycles import CyclesRenderer, settings_from_spec  # imports bpy: only when a spec asks for Cycles

    return CyclesRenderer(settings_from_spec(spec.render.cycles), boundary_depth_jump=spec.outputs.boundary_depth_jump)


# render.renderer -> the renderer configured from the spec
RENDERERS: dict[str, Callable[[Spec], Renderer]] = {"raycast": _raycast, "cycles": _cycles}


def make_renderer(spec: Spec) -> Renderer:
    """The renderer the spec names, configured from it."""
    try:
        build = RENDERERS[spec.render.renderer]
    except KeyError:
        raise ValueError(f"render.renderer: unknown renderer {spec.render.renderer!r}") from None
    return build(spec)
