"""Mesh sources, normalised to a common frame.

Sources: ``primitive:NAME``, ``pyvista:NAME`` (the meshes pyvista bundles), ``library:FAMILY[:N]``
(procedural families, :mod:`worldgen.asset_library`), ``list:PATH`` (the original WorldGen asset
list), a mesh path, and local copies of two public datasets in their own layouts:
``shapenet:ROOT[/SYNSET[/MODEL]]`` (ShapeNetCore.v2: ``ROOT/SYNSET/MODEL/models/model_normalized.obj``,
class from ``ROOT/taxonomy.json`` when present) and ``gso:ROOT[/NAME]`` (Google Scanned Objects:
``ROOT/NAME/meshes/model.obj`` with ``ROOT/NAME/materials/textures/``).

Every asset comes out centred at its centre of mass and scaled so its longest bounding-box side
is 1 m (ShapeNet's y-up models are turned z-up first): generators then pick sizes without knowing
where a model came from, and physics can put the inertial frame at the mesh origin. Loaded assets
are kept in the process's one cache (:data:`CACHE`: primitives, library variants and files, the
files valid while their mtimes hold) and parsed files, after first processing, on disk under
``$WORLDGEN_CACHE/assets`` keyed by the content hash of the mesh and its material, so a dataset
of thousands of models is parsed once per machine. :func:`list_source` names a source's assets
without loading them; generators load only the ones a scene uses.

Meshes that are not closed 2-manifolds (open boundaries, non-manifold edges, degenerate faces)
are still usable for rendering; they get a warning and ``Asset.collision_ok = False``, and
generators then give them a convex-hull collision shape.

The package, by concern: :mod:`.model` (the asset, normalising, validating), :mod:`.sources` (the
source forms), :mod:`.datasets` (ShapeNetCore.v2 and GSO layouts), :mod:`.files` (mesh files and the
disk cache), :mod:`.mtl` (the .mtl parser), :mod:`.memory` (the in-process cache).
"""

from .files import MESH_SUFFIXES
from .memory import CACHE, AssetCache
from .model import Asset, AssetError, AssetRef, normalise, validate
from .sources import PRIMITIVES, PYVISTA_MESHES, check_source, list_source, load_source

__all__ = [
    "CACHE",
    "MESH_SUFFIXES",
    "PRIMITIVES",
    "PYVISTA_MESHES",
    "Asset",
    "AssetCache",
    "AssetError",
    "AssetRef",
    "check_source",
    "list_source",
    "load_source",
    "normalise",
    "validate",
]
