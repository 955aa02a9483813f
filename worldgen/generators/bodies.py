"""Typed bodies of a physics-driven scene, and the one builder that simulates them (pile, fragmentation).

A :class:`Body` is what crosses from a generator's layout code to the simulation and back to the
scene: the simulated rigid body (mesh, initial pose, mass, contact parameters) together with what
only the scene needs (name, semantic class, material, shading). :func:`simulate` turns the spec's
scripted pushes and kinematic pushers into simulator input, runs Bullet and returns every body
(pushers appended) with its recorded poses; pile and fragmentation both build their scenes
through it, so the two cannot drift apart in body order or in how the physics stream is drawn.

The mass rule: a body of density rho weighs rho times the volume of the solid it depicts,
:func:`solid_volume` (the mesh's own volume when the mesh is closed). The collision shape (usually
the convex hull) is only what Bullet collides with: a torus collides as a filled disc but weighs
what a ring of its material weighs. Open meshes enclose no volume, so theirs is the hull's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..assets import Asset, load_source
from ..physics import RigidBody, SimResult, run
from ..randomness import draw
from ..scene import Material, SceneObject
from ..spec import ObjectSpec, PhysicsSpec, Spec
from ..transforms import pose_matrix
from . import simulation

GROUND_THICKNESS = 0.2  # metres; the ground's top face is z = 0


@dataclass
class Body:
    """One object of a physics-driven scene: the simulated rigid body and how the scene shows it."""

    name: str
    rigid: RigidBody  # mesh (local frame), initial pose, dynamic, mass, friction, restitution, collision ...
    semantic_class: int
    material: Material
    smooth: bool = False

    @property
    def mesh(self) -> trimesh.Trimesh:
        return self.rigid.mesh

    def scene_object(self, poses: np.ndarray, instance_id: int, **overrides) -> SceneObject:
        """The scene's object for this body, moving along ``poses``; ``overrides`` replace any field."""
        fields = dict(
            name=self.name,
            mesh=self.rigid.mesh,
            semantic_class=self.semantic_class,
            material=self.material,
            dynamic=self.rigid.dynamic,
            smooth=self.smooth,
        )
        fields.update(overrides)
        return SceneObject(poses=poses, instance_id=instance_id, **fields)


def solid_volume(mesh: trimesh.Trimesh) -> float:
    """Cubic metres of the solid ``mesh`` depicts: its own volume when closed, else its convex hull's.

    Closedness is judged on the geometry (vertices split at UV or normal seams are merged first),
    the volume itself is the mesh's, so a closed mesh's mass does not depend on how it was merged.
    """
    geo = mesh.copy()
    geo.merge_vertices(merge_tex=True, merge_norm=True)
    if geo.is_watertight and geo.is_winding_consistent and mesh.volume > 0:
        return float(mesh.volume)
    return float(mesh.convex_hull.volume)


def body_mass(phys: PhysicsSpec, mesh: trimesh.Trimesh, rng: np.random.Generator, prng: np.random.Generator) -> float:
    """kg of a dropped object: density (from ``rng``) times :func:`solid_volume`, or the spec's ``mass`` (``prng``).

    The density is drawn even when ``mass`` replaces it, so switching ``mass`` on leaves the layout stream as it was.
    """
    mass = draw(phys.density, rng) * solid_volume(mesh)
    return draw(phys.mass, prng) if phys.mass is not None else mass


def explicit_asset(obj: ObjectSpec) -> Asset:
    """The asset of a spec's ``[[objects]]`` entry (its ``mesh`` source names exactly one)."""
    return load_source(obj.mesh, Path("/"))[0]


def ground(size: float, color, phys: PhysicsSpec, rng: np.random.Generator, cls: dict[str, int]) -> Body:
    """The static ground box, its top face at z = 0."""
    mesh = trimesh.creation.box(extents=(size, size, GROUND_THICKNESS))
    rigid = RigidBody(
        mesh=mesh,
        pose=pose_matrix((0.0, 0.0, -GROUND_THICKNESS / 2)),
        dynamic=False,
        mass=1.0,
        friction=draw(phys.friction, rng),
        restitution=draw(phys.restitution, rng),
        collision="box",
    )
    return Body("ground", rigid, cls["ground"], Material("ground", tuple(color), roughness=0.9), smooth=False)


def explicit_bodies(
    spec: Spec, phys: PhysicsSpec, rng: np.random.Generator, prng: np.random.Generator, cls: dict[str, int]
) -> tuple[list[Body], list[tuple[np.ndarray, float]]]:
    """Bodies of the spec's [[objects]], and (centre, radius) of each for placing others around them."""
    out: list[Body] = []
    placed: list[tuple[np.ndarray, float]] = []
    for obj in spec.objects:
        asset = explicit_asset(obj)
        mesh = asset.mesh.copy()
        mesh.apply_scale(draw(obj.scale, rng))
        rot = Rotation.from_euler("xyz", draw(list(obj.rotation), rng), degrees=True)
        pose = pose_matrix(draw(list(obj.position), rng), rot)
        category = obj.class_name or asset.category
        mass = draw(obj.mass, rng) if obj.mass is not None else draw(phys.density, rng) * solid_volume(mesh)
        collision = obj.collision or (
            "mesh" if not obj.dynamic else simulation.collision_for(phys, category, asset.collision_ok)
        )
        if collision == "convex_decomposition" and not asset.collision_ok:
            collision = "convex_hull"
        extra = simulation.body_options(phys, prng)
        friction, restitution = draw(phys.friction, rng), draw(phys.restitution, rng)
        mat = obj.material
        material = Material(
            obj.name,
            tuple(draw(list(mat.color), rng)),
            draw(mat.roughness, rng),
            draw(mat.metallic, rng),
            mat.texture or asset.texture,
        )
        rigid = RigidBody(
            mesh=mesh,
            pose=pose,
            dynamic=obj.dynamic,
            mass=mass,
            friction=friction,
            restitution=restitution,
            collision=collision,
            **extra,
        )
        out.append(Body(obj.name, rigid, cls[category], material, smooth=asset.smooth))
        placed.append((pose[:3, 3], float(np.linalg.norm(mesh.bounding_box.extents)) / 2))
    return out, placed


def simulate(
    bodies: list[Body],
    objects: int,
    numbered: dict[int, int],
    phys: PhysicsSpec,
    where: str,
    fps: float,
    frames: int,
    prng: np.random.Generator,
    cls: dict[str, int],
    on_step=None,
) -> tuple[list[Body], SimResult]:
    """Simulate ``bodies`` with the spec's pushes and pushers; returns (bodies + pushers, result).

    ``bodies`` start with the ground and the ``objects`` bodies of the spec's [[objects]]. A push names
    its object by one of those names or by a number, which ``numbered`` maps to an index of ``bodies``.
    Draws from ``prng`` in a fixed order (pushes, pushers, fields); ``on_step`` is
    :func:`worldgen.physics.run`'s hook.
    """
    body_of: dict[int | str, int] = dict(numbered)
    body_of.update({b.name: k for k, b in enumerate(bodies[1 : 1 + objects], 1)})
    pushes = simulation.pushes(phys, body_of, where, prng)
    pushers = [
        Body(
            f"pusher_{j}",
            rigid,
            cls["pusher"],
            Material(f"pusher_{j}", tuple(phys.pushers[j].color), roughness=0.6),
            smooth=False,
        )
        for j, rigid in enumerate(simulation.pusher_bodies(phys, fps, prng))
    ]
    everything = bodies + pushers
    settings = simulation.settings(phys, prng, pushes)
    return everything, run([b.rigid for b in everything], settings, frames, fps, on_step=on_step)
