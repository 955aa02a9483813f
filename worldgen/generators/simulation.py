"""From a spec's physics table to the simulator's inputs, shared by the physics-driven generators.

Everything drawn here comes from the scene's own physics stream (``STREAM_PHYSICS``), so
switching on a physics option never moves the layout of the scene (positions, sizes, assets).
"""

from __future__ import annotations

import numpy as np
import trimesh

from .. import forcefields as ff
from ..physics import KinematicPath, PhysicsSettings, Push, RigidBody, Settle
from ..randomness import draw
from ..spec import PhysicsSpec, PusherSpec
from ..transforms import pose_matrix

STREAM_PHYSICS = 3


def _keyed(strength: float, keys) -> ff.Keyed:
    if not keys:
        return ff.Keyed.constant(strength)
    return ff.Keyed(tuple(float(t) for t, _ in keys), tuple(float(strength) * float(v) for _, v in keys))


def _region(r, rng) -> ff.Region:
    return ff.Region(
        kind=r.shape,
        centre=tuple(draw(list(r.centre), rng)),
        radius=draw(r.radius, rng),
        low=tuple(draw(list(r.low), rng)),
        high=tuple(draw(list(r.high), rng)),
    )


def force_fields(phys: PhysicsSpec, rng: np.random.Generator) -> tuple:
    out = []
    for f in phys.fields:
        strength = _keyed(draw(f.strength, rng), f.keys)
        region = _region(f.region, rng)
        if f.type == "wind":
            out.append(
                ff.Wind(
                    direction=tuple(draw(list(f.direction), rng)),
                    strength=strength,
                    turbulence=draw(f.turbulence, rng),
                    turbulence_scale=f.turbulence_scale,
                    turbulence_period=f.turbulence_period,
                    drag_coefficient=draw(f.drag_coefficient, rng),
                    seed=int(rng.integers(2**31)),
                    region=region,
                )
            )
        elif f.type == "drag":
            out.append(ff.Drag(strength=strength, region=region))
        elif f.type == "vortex":
            out.append(
                ff.Vortex(
                    centre=tuple(draw(list(f.centre), rng)),
                    axis=tuple(draw(list(f.axis), rng)),
                    strength=strength,
                    inflow=draw(f.inflow, rng),
                    region=region,
                )
            )
        else:
            out.append(
                ff.Attractor(
                    point=tuple(draw(list(f.centre), rng)),
                    strength=strength,
                    falloff=f.falloff,
                    min_distance=f.min_distance,
                    region=region,
                )
            )
    return tuple(out)


def settings(phys: PhysicsSpec, rng: np.random.Generator, pushes: tuple = ()) -> PhysicsSettings:
    settle = None
    if phys.record == "settled":
        s = phys.settle
        settle = Settle(speed=s.speed, angular_speed=s.angular_speed, hold=s.hold, timeout=s.timeout)
    return PhysicsSettings(
        gravity=(0.0, 0.0, phys.gravity),
        timestep=phys.timestep,
        substeps=phys.substeps,
        warmup=phys.warmup,
        fields=force_fields(phys, rng),
        settle=settle,
        pushes=tuple(pushes),
    )


def body_options(phys: PhysicsSpec, rng: np.random.Generator) -> dict:
    """Per-object RigidBody keywords beyond friction and restitution (drawn per object)."""
    margin = phys.collision_margin
    return dict(
        rolling_friction=draw(phys.rolling_friction, rng),
        linear_damping=draw(phys.linear_damping, rng),
        angular_damping=draw(phys.angular_damping, rng),
        collision_margin=None if margin is None else draw(margin, rng),
    )


def collision_for(phys: PhysicsSpec, category: str, collision_ok: bool) -> str:
    """The spec's collision shape for a dynamic object of ``category``; invalid meshes fall back to the hull."""
    shape = phys.collision_by_class.get(category, phys.collision)
    if shape == "convex_decomposition" and not collision_ok:
        return "convex_hull"
    return shape


def pusher_mesh(p: PusherSpec, size) -> trimesh.Trimesh:
    if p.shape == "box":
        return trimesh.creation.box(extents=size)
    if p.shape == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=size[0] / 2)
    return trimesh.creation.cylinder(radius=size[0] / 2, height=size[2], sections=32)


def pusher_bodies(phys: PhysicsSpec, fps: float, rng: np.random.Generator) -> list[RigidBody]:
    """Kinematic pushers: path frames become seconds since frame 0."""
    out = []
    for p in phys.pushers:
        size = [float(x) for x in draw(list(p.size), rng)]
        times = np.array([pt.frame / fps for pt in p.path])
        positions = np.array([draw(list(pt.position), rng) for pt in p.path], dtype=np.float64)
        out.append(
            RigidBody(
                mesh=pusher_mesh(p, size),
                pose=pose_matrix(positions[0]),
                dynamic=True,
                mass=p.mass,
                friction=draw(p.friction, rng),
                restitution=0.0,
                collision=p.shape,
                path=KinematicPath(times, positions),
            )
        )
    return out


def pushes(phys: PhysicsSpec, body_of: dict, where: str, rng: np.random.Generator) -> tuple:
    """Push specs with objects resolved to body indices via ``body_of`` (int index or name -> body)."""
    out = []
    for i, p in enumerate(phys.pushes):
        if p.object not in body_of:
            raise ValueError(f"{where}.pushes[{i}].object: no object {p.object!r} in this scene")
        out.append(
            Push(
                frame=p.frame,
                body=body_of[p.object],
                impulse=tuple(draw(list(p.impulse), rng)),
                point=tuple(draw(list(p.point), rng)),
            )
        )
    return tuple(out)
