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
import trimesh
from scipy.spatial.transform import Rotation

from ..assets import Asset, AssetRef, list_source, load_source
from ..physics import RigidBody, run
from ..randomness import draw, scene_rng
from ..scene import Material, Scene, SceneObject
from ..spec import ObjectSpec, PhysicsSpec, Spec
from . import simulation
from .common import STREAM_LAYOUT, make_camera, make_sun
from ..transforms import pose_matrix

GROUND_THICKNESS = 0.2


def _pool(spec: Spec) -> list[AssetRef]:
    return [a for src in spec.generator.pile.assets for a in list_source(src, Path("/"))]


def _explicit_asset(obj: ObjectSpec) -> Asset:
    return load_source(obj.mesh, Path("/"))[0]


def class_names(spec: Spec) -> list[str]:
    """The dataset-wide class table: id k names class k; 0 is background, 1 the ground."""
    names = {a.category for a in _pool(spec)}
    names |= {o.class_name or _explicit_asset(o).category for o in spec.objects}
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


def ground_entry(size: float, color, phys: PhysicsSpec, rng: np.random.Generator, cls: dict) -> dict:
    """The static ground box, its top face at z = 0."""
    ground_mesh = trimesh.creation.box(extents=(size, size, GROUND_THICKNESS))
    ground_pose = pose_matrix((0.0, 0.0, -GROUND_THICKNESS / 2))
    return dict(name="ground", mesh=ground_mesh, pose=ground_pose, dynamic=False, mass=1.0,
                cls=cls["ground"], smooth=False, collision="box", friction=draw(phys.friction, rng),
                restitution=draw(phys.restitution, rng), extra={},
                material=Material("ground", tuple(color), roughness=0.9))


def explicit_entries(spec: Spec, phys: PhysicsSpec, rng: np.random.Generator, prng: np.random.Generator,
                     cls: dict) -> tuple[list[dict], list[tuple[np.ndarray, float]]]:
    """Body entries of the spec's [[objects]], and (centre, radius) of each for placing others around them."""
    entries = []
    placed: list[tuple[np.ndarray, float]] = []
    for obj in spec.objects:
        asset = _explicit_asset(obj)
        mesh = asset.mesh.copy()
        mesh.apply_scale(draw(obj.scale, rng))
        rot = Rotation.from_euler("xyz", draw(list(obj.rotation), rng), degrees=True)
        pose = pose_matrix(draw(list(obj.position), rng), rot)
        mat = obj.material
        volume = mesh.convex_hull.volume
        mass = draw(obj.mass, rng) if obj.mass is not None else draw(phys.density, rng) * volume
        collision = obj.collision or ("mesh" if not obj.dynamic else
                                      simulation.collision_for(phys, obj.class_name or asset.category,
                                                               asset.collision_ok))
        if collision == "convex_decomposition" and not asset.collision_ok:
            collision = "convex_hull"
        entries.append(dict(name=obj.name, mesh=mesh, pose=pose, dynamic=obj.dynamic, mass=mass,
                            cls=cls[obj.class_name or asset.category], smooth=asset.smooth,
                            collision=collision, extra=simulation.body_options(phys, prng),
                            friction=draw(phys.friction, rng), restitution=draw(phys.restitution, rng),
                            material=Material(obj.name, tuple(draw(list(mat.color), rng)), draw(mat.roughness, rng),
                                              draw(mat.metallic, rng), mat.texture or asset.texture)))
        placed.append((pose[:3, 3], float(np.linalg.norm(mesh.bounding_box.extents)) / 2))
    return entries, placed


def generate(spec: Spec, index: int) -> Scene:
    ds, pile = spec.dataset, spec.generator.pile
    phys = pile.physics
    rng = scene_rng(ds.seed, index, STREAM_LAYOUT)
    prng = scene_rng(ds.seed, index, simulation.STREAM_PHYSICS)
    classes = class_names(spec)
    cls = {name: i for i, name in enumerate(classes)}

    entries = [ground_entry(pile.ground_size, pile.ground_color, phys, rng, cls)]
    explicit, placed = explicit_entries(spec, phys, rng, prng, cls)
    entries += explicit

    pool = _pool(spec)
    dropped_first = len(entries)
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
        mass = draw(phys.density, rng) * mesh.convex_hull.volume
        if phys.mass is not None:
            mass = draw(phys.mass, prng)
        entries.append(dict(name=f"{asset.name}_{k}", mesh=mesh, pose=pose, dynamic=True,
                            mass=mass, cls=cls[asset.category], smooth=asset.smooth,
                            collision=simulation.collision_for(phys, asset.category, asset.collision_ok),
                            friction=draw(phys.friction, rng), restitution=draw(phys.restitution, rng),
                            extra=simulation.body_options(phys, prng),
                            material=Material(asset.name, tuple(color), roughness=float(rng.uniform(0.3, 0.9)),
                                              texture=asset.texture)))

    body_of = {k - dropped_first: k for k in range(dropped_first, len(entries))}
    body_of.update({e["name"]: k for k, e in enumerate(entries[1:dropped_first], 1)})
    pushes = simulation.pushes(phys, body_of, "generator.pile.physics", prng)
    bodies = [RigidBody(mesh=e["mesh"], pose=e["pose"], dynamic=e["dynamic"], mass=e["mass"],
                        friction=e["friction"], restitution=e["restitution"], collision=e["collision"], **e["extra"])
              for e in entries]
    for j, body in enumerate(simulation.pusher_bodies(phys, ds.fps, prng)):
        bodies.append(body)
        color = tuple(phys.pushers[j].color)
        entries.append(dict(name=f"pusher_{j}", mesh=body.mesh, dynamic=True, cls=cls["pusher"], smooth=False,
                            material=Material(f"pusher_{j}", color, roughness=0.6)))
    settings = simulation.settings(phys, prng, pushes)
    poses = run(bodies, settings, ds.frames, ds.fps).poses

    objects = [SceneObject(name=e["name"], mesh=e["mesh"], poses=poses[i], instance_id=i + 1,
                           semantic_class=e["cls"], material=e["material"], dynamic=e["dynamic"], smooth=e["smooth"])
               for i, e in enumerate(entries)]
    return Scene(index=index, seed=ds.seed, fps=ds.fps, frames=ds.frames, objects=objects,
                 cameras=[make_camera(spec, index)], lights=[make_sun(spec, index)], class_names=classes,
                 background_color=tuple(spec.render.background))
