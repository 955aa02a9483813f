"""Object pile: assets dropped onto a ground plane and moved by Bullet physics.

Randomness is split into independent streams (layout, camera, light), so changing the camera
of a spec leaves the pile of every scene exactly as it was.
"""

from __future__ import annotations

import colorsys
import math
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..assets import Asset, load_source
from ..physics import PhysicsSettings, RigidBody, simulate
from ..randomness import draw, scene_rng
from ..scene import Material, Scene, SceneObject
from ..spec import ObjectSpec, Spec
from .common import STREAM_LAYOUT, make_camera, make_sun
from ..transforms import pose_matrix

GROUND_THICKNESS = 0.2


def _pool(spec: Spec) -> list[Asset]:
    return [a for src in spec.generator.pile.assets for a in load_source(src, Path("/"))]


def _explicit_asset(obj: ObjectSpec) -> Asset:
    return load_source(obj.mesh, Path("/"))[0]


def class_names(spec: Spec) -> list[str]:
    """The dataset-wide class table: id k names class k; 0 is background, 1 the ground."""
    names = {a.category for a in _pool(spec)}
    names |= {o.class_name or _explicit_asset(o).category for o in spec.objects}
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


def generate(spec: Spec, index: int) -> Scene:
    ds, pile = spec.dataset, spec.generator.pile
    phys = pile.physics
    rng = scene_rng(ds.seed, index, STREAM_LAYOUT)
    classes = class_names(spec)
    cls = {name: i for i, name in enumerate(classes)}

    ground_mesh = trimesh.creation.box(extents=(pile.ground_size, pile.ground_size, GROUND_THICKNESS))
    ground_pose = pose_matrix((0.0, 0.0, -GROUND_THICKNESS / 2))
    entries = [dict(name="ground", mesh=ground_mesh, pose=ground_pose, dynamic=False, mass=1.0,
                    cls=cls["ground"], smooth=False, collision="box", friction=draw(phys.friction, rng),
                    restitution=draw(phys.restitution, rng),
                    material=Material("ground", tuple(pile.ground_color), roughness=0.9))]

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
        entries.append(dict(name=obj.name, mesh=mesh, pose=pose, dynamic=obj.dynamic, mass=mass,
                            cls=cls[obj.class_name or asset.category], smooth=asset.smooth,
                            collision="convex_hull" if obj.dynamic else "mesh",
                            friction=draw(phys.friction, rng), restitution=draw(phys.restitution, rng),
                            material=Material(obj.name, tuple(draw(list(mat.color), rng)), draw(mat.roughness, rng),
                                              draw(mat.metallic, rng), mat.texture or asset.texture)))
        placed.append((pose[:3, 3], float(np.linalg.norm(mesh.bounding_box.extents)) / 2))

    pool = _pool(spec)
    for k in range(draw(pile.count, rng)):
        asset = pool[int(rng.integers(len(pool)))]
        mesh = asset.mesh.copy()  # assets come normalised to a 1 m longest side
        mesh.apply_scale(draw(pile.size, rng))
        rot = Rotation.random(random_state=rng)
        r = float(np.max(np.linalg.norm(mesh.vertices, axis=1)))
        angle, radius = rng.uniform(0, 2 * math.pi), pile.spread * math.sqrt(rng.uniform(0, 1))
        xy = np.array([radius * math.cos(angle), radius * math.sin(angle)])
        z = _drop_height(placed, xy, r, draw(pile.drop_height, rng) + r)
        pose = pose_matrix((xy[0], xy[1], z), rot)
        placed.append((pose[:3, 3], r))
        color = asset.base_color if asset.base_color is not None else _random_color(rng)
        entries.append(dict(name=f"{asset.name}_{k}", mesh=mesh, pose=pose, dynamic=True,
                            mass=draw(phys.density, rng) * mesh.convex_hull.volume, cls=cls[asset.category],
                            smooth=asset.smooth, collision="convex_hull", friction=draw(phys.friction, rng),
                            restitution=draw(phys.restitution, rng),
                            material=Material(asset.name, tuple(color), roughness=float(rng.uniform(0.3, 0.9)),
                                              texture=asset.texture)))

    settings = PhysicsSettings(gravity=(0.0, 0.0, phys.gravity), timestep=phys.timestep, substeps=phys.substeps,
                               warmup=phys.warmup)
    bodies = [RigidBody(mesh=e["mesh"], pose=e["pose"], dynamic=e["dynamic"], mass=e["mass"],
                        friction=e["friction"], restitution=e["restitution"], collision=e["collision"])
              for e in entries]
    poses = simulate(bodies, settings, ds.frames, ds.fps)

    objects = [SceneObject(name=e["name"], mesh=e["mesh"], poses=poses[i], instance_id=i + 1,
                           semantic_class=e["cls"], material=e["material"], dynamic=e["dynamic"], smooth=e["smooth"])
               for i, e in enumerate(entries)]
    return Scene(index=index, seed=ds.seed, fps=ds.fps, frames=ds.frames, objects=objects,
                 cameras=[make_camera(spec, index)], lights=[make_sun(spec, index)], class_names=classes,
                 background_color=tuple(spec.render.background))
