"""Renderers turn a Scene into per-frame arrays; only the shard writer writes files.

A renderer has ``name`` and ``render(scene, camera_index, modalities) -> list[dict]`` (one dict
of arrays per frame, see docs/FORMAT.md for names, dtypes and conventions).
"""

from __future__ import annotations

from ..spec import Spec


def make_renderer(spec: Spec):
    """The renderer the spec names, configured from it."""
    if spec.render.renderer == "raycast":
        from .raycast import RaycastRenderer

        return RaycastRenderer(boundary_depth_jump=spec.outputs.boundary_depth_jump, textures=spec.render.raycast.textures)
    if spec.render.renderer == "cycles":
        from .cycles import CyclesRenderer, settings_from_spec

        return CyclesRenderer(settings_from_spec(spec.render.cycles), boundary_depth_jump=spec.outputs.boundary_depth_jump)
    raise ValueError(f"render.renderer: unknown renderer {spec.render.renderer!r}")
