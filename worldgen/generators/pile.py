"""Object pile: assets dropped onto a ground plane and moved by Bullet physics.

Randomness is split into independent streams (layout, camera, light, physics extras), so
changing the camera of a spec leaves the pile of every scene exactly as it was, and switching on
a physics option (fields, damping, pushes, pushers ...) leaves the initial layout unchanged.
Body order, and so instance ids: ground, [[objects]], dropped objects, pushers.
"""

from __future__ import annotations

import colorsys
import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..assets import AssetRef, list_source
from ..physics import RigidBody
from ..randomness import draw, scene_rng
from ..scene import Material, Scene
from ..spec import Spec
from ..transforms import pose_matrix
from . import simulation
from .bodies import Body, body_mass, explicit_asset, explicit_bodies, ground, simulate
from .common import STREAM_LAYOUT, make_camera, make_sun


def _pool(spec: Spec) -> list[AssetRef]:
    return [a for src in spec.generator.pile.assets for a in list_source(src, Path("/"))]


def class_names(spec: Spec) -> list[str]:
    """The dataset-wide class table: id k names class k; 0 is background, 1 the ground."""
    names = {a.category for a in _pool(spec)}
    names |= {o.class_name or explicit_asset(o).category for o in spec.objects}
    names |= {"pusher"} if spec.generator.pile.physics.pushers else set()
    return ["background", "ground", *sorted(names - {"background", "ground"})]


def _random_color(rng: np.random.Generator) -> tuple[float, float, float]:
    h, s, v = rng.uniform(0, 1), rng.uniform(0.35, 0.9), rng.uniform(0.45, 0.95)
    return colorsys.hsv_to_rgb(h, s, v)


def _drop_height(placed: list[tuple[np.ndarray, float]], xy: np.ndarray, r: float, floor: float) -> float:
    """Lowest centre height >= floor at which a sphere of radius r at xy clears every placed sphere."""
    z = floor
    for centre, rj in placed:
        d = np.linalg.norm(xy - centre[:2])
        if d < r + rj:
            z = max(z, centre[2] + math.sqrt((r + rj) ** 2 - d**2) + 1e-3)
    return z


def dropped_bodies(
    spec: Spec,
    rng: np.random.Generator,
    prng: np.random.Generator,
    cls: dict[str, int],
    placed: list[tuple[np.ndarray, float]],
) -> list[Body]:
    """The pile's dropped objects, each placed above ``placed`` (and appended to it) so none starts overlapping."""
    pile = spec.generator.pile
    phys = pile.physics
    pool = _pool(spec)
    out = []
    for k in range(draw(pile.count, rng)):
        asset = pool[int(rng.integers(len(pool)))].load()
        mesh = asset.mesh  # a fresh copy, normalised to a 1 m longest side
        mesh.apply_scale(draw(pile.size, rng))
        rot = Rotation.random(random_state=rng)
        r = float(np.max(np.linalg.norm(mesh.vertices, axis=1)))
        angle, radius = rng.uniform(0, 2 * math.pi), pile.spread * math.sqrt(rng.uniform(0, 1))
        xy = np.array([radius * math.cos(angle), radius * math.sin(angle)])
        z = _drop_height(placed, xy, r, draw(pile.drop_height, rng) + r)
        pose = pose_matrix((xy[0], xy[1], z), rot)
        placed.append((pose[:3, 3], r))
        color = asset.base_color if asset.base_color is not None else _random_color(rng)
        mass = body_mass(phys, mesh, rng, prng)
        collision = simulation.collision_for(phys, asset.category, asset.collision_ok)
        friction, restitution = draw(phys.friction, rng), draw(phys.restitution, rng)
        rigid = RigidBody(
            mesh=mesh,
            pose=pose,
            dynamic=True,
            mass=mass,
            friction=friction,
            restitution=restitution,
            collision=collision,
            **simulation.body_options(phys, prng),
        )
        material = Material(asset.name, tuple(color), roughness=float(rng.uniform(0.3, 0.9)), texture=asset.texture)
        out.append(Body(f"{asset.name}_{k}", rigid, cls[asset.category], material, smooth=asset.smooth))
    return out


def generate(spec: Spec, index: int) -> Scene:
    ds, pile = spec.dataset, spec.generator.pile
    phys = pile.physics
    rng = scene_rng(ds.seed, index, STREAM_LAYOUT)
    prng = scene_rng(ds.seed, index, simulation.STREAM_PHYSICS)
    classes = class_names(spec)
    cls = {name: i for i, name in enumerate(classes)}

    bodies = [ground(pile.ground_size, pile.ground_color, phys, rng, cls)]
    explicit, placed = explicit_bodies(spec, phys, rng, prng, cls)
    bodies += explicit
    dropped = dropped_bodies(spec, rng, prng, cls, placed)
    numbered = {k: len(bodies) + k for k in range(len(dropped))}  # pushes name dropped objects by number
    bodies, result = simulate(
        bodies + dropped, len(explicit), numbered, phys, "generator.pile.physics", ds.fps, ds.frames, prng, cls
    )
    objects = [b.scene_object(result.poses[i], instance_id=i + 1) for i, b in enumerate(bodies)]
    return Scene(
        index=index,
        seed=ds.seed,
        fps=ds.fps,
        frames=ds.frames,
        objects=objects,
        cameras=[make_camera(spec, index)],
        lights=[make_sun(spec, index)],
        class_names=classes,
        background_color=tuple(spec.render.background),
    )
