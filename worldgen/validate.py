"""The validation step after parsing: every file a spec names is opened, so a bad one fails before rendering.

:func:`worldgen.spec.load_spec` checks what the spec itself says (types, ranges, cross-field rules) and
needs nothing above the spec layer; whether an asset, a hole mask or an OSM extract can actually be read
needs the modules that read them, so it is checked here, after parsing, with the same one-line
``<spec file>: <key path>: <problem>`` errors. The CLI runs both (:func:`load_checked_spec`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from .assets import AssetError, check_source, list_source
from .spec import FragmentationSpec, Spec, SpecError, load_spec
from .tasks.holes import HoleError, check_mask_file


def load_checked_spec(path: str | Path, overrides: Sequence[str] = ()) -> Spec:
    """:func:`worldgen.spec.load_spec`, then :func:`check_spec_files`: what a command that renders calls."""
    spec = load_spec(path, overrides)
    check_spec_files(spec, str(path))
    return spec


def check_spec_files(spec: Spec, source: str) -> None:
    """Load every asset the spec names, so a missing or broken file fails before any rendering."""
    checks = [
        (f"generator.pile.assets[{i}]", s)
        for i, s in enumerate(spec.generator.pile.assets)
        if spec.generator.kind == "pile"
    ]
    if spec.generator.kind == "fragmentation":
        frag = spec.generator.fragmentation or FragmentationSpec()
        checks += [(f"generator.fragmentation.targets[{i}]", s) for i, s in enumerate(frag.targets)]
        checks += [("generator.fragmentation.projectile.mesh", frag.shot().mesh)] if frag.shot() else []
    checks += [(f"objects[{i}].mesh", o.mesh) for i, o in enumerate(spec.objects)]
    if spec.generator.kind == "dodge":
        checks += [
            (f"generator.dodge.throws[{i}].object", t.object)
            for i, t in enumerate(spec.generator.task().throws)
            if t.object not in ("ball", "car", "airplane", "quadrotor")
        ]
    if spec.generator.kind == "gap":
        for i, hole in enumerate(spec.generator.task().holes):
            try:
                if hole.mask is not None:
                    check_mask_file(hole.mask)
            except HoleError as e:
                raise SpecError(f"{source}: generator.gap.holes[{i}].mask: {e}") from None
    if spec.generator.kind == "city":
        from .generators.city.osm import OsmError, read_osm  # only for city specs: pyproj/osmium import slowly

        try:
            read_osm(spec.generator.city.osm)
        except OsmError as e:
            raise SpecError(f"{source}: generator.city.osm: {e}") from None
    for key, src in checks:
        try:
            check_source(src, Path("/"))
        except AssetError as e:
            raise SpecError(f"{source}: {key}: {e}") from None
    if spec.generator.kind == "fragmentation":
        for i, src in enumerate(frag.targets):  # fracture needs a solid: a first asset that is not one fails now
            first = list_source(src, Path("/"))[0].load()
            if not first.collision_ok:
                raise SpecError(
                    f"{source}: generator.fragmentation.targets[{i}]: {first.name} is not a closed "
                    f"solid (fracture needs a watertight mesh)"
                )
    for i, o in enumerate(spec.objects):
        tex = o.material.texture
        if tex is not None and not Path(tex).is_file():
            raise SpecError(f"{source}: objects[{i}].material.texture: no such file: {tex}")
    cyc = spec.render.cycles
    if cyc.lighting.hdri is not None and not Path(cyc.lighting.hdri).is_file():
        raise SpecError(f"{source}: render.cycles.lighting.hdri: no such file: {cyc.lighting.hdri}")
    if cyc.materials.photo_folder is not None and not Path(cyc.materials.photo_folder).is_dir():
        raise SpecError(f"{source}: render.cycles.materials.photo_folder: no such folder: {cyc.materials.photo_folder}")
