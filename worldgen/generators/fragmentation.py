"""Fragmentation: an object standing on the ground breaks into Voronoi fragments when it is hit.

The target is one rigid body until the trigger fires: the projectile's first contact with it
(with a contact impulse above ``fracture.threshold``) or the total force of the spec's fields on
it exceeding the threshold. At that step the body is replaced by its fragments
(:mod:`worldgen.fracture`, seeds uniform or clustered round the impact point), each a new body
at the target's pose with the target's rigid velocity field (v + w x r at its centre of mass) and
its share of the mass (by volume). Bullet's whole-body answer to the hit is undone for that step
(target and projectile keep their pre-step velocities), and the impulse then reaches the pieces
through Bullet's contacts with the ones the projectile actually strikes: momentum is conserved
and a bullet passes through a cup, knocking out only what is in its way.

The break frame ``d`` is the first recorded frame whose simulation step is at or after the break
step (the first frame recorded after the swap). Before it the scene shows the intact target (one
object, one instance id, the target's class); from it on the target is invisible
(``SceneObject.visible``) and the fragments are visible, each with its own instance id, the class
``fragment of <class>``, ``SceneObject.parent`` (the target's name) and ``detached_from = d``; the
NPZ carries ``object_visible`` and ``object_parents``. While invisible, the
fragments sit in their rest arrangement inside the target (they tile it, so flow from frame d back
to d - 1 is exact and the renderers carry the target's surface points forward with the fragment
that holds them); the invisible target keeps its last recorded pose. If the trigger never fires,
the target is one ordinary object.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..assets import list_source, load_source
from ..forcefields import BodyState, total_force
from ..fracture import FractureError, fracture, inside_points
from ..physics import HULL_MARGIN, RigidBody, SimResult, World
from ..randomness import draw, scene_rng
from ..scene import Material, Scene, SceneObject
from ..spec import FragmentationSpec, Spec
from ..transforms import invert, pose_matrix
from . import simulation
from .bodies import Body, body_mass, explicit_asset, explicit_bodies, ground, simulate
from .common import STREAM_LAYOUT, make_camera, make_sun

STREAM_FRACTURE = 4
OVERLAP_TOLERANCE = 1e-4  # metres of hull overlap between sibling fragments that Bullet may resolve itself
RECHECK_STEPS = 10  # steps between checks whether overlapping sibling pairs have come apart


def _frag_spec(spec: Spec) -> FragmentationSpec:
    return spec.generator.fragmentation or FragmentationSpec()


def _targets(spec: Spec):
    return [ref for src in _frag_spec(spec).targets for ref in list_source(src, Path("/"))]


def fragment_class(name: str) -> str:
    return f"fragment of {name}"


def class_names(spec: Spec) -> list[str]:
    frag = _frag_spec(spec)
    names = set()
    for ref in _targets(spec):
        c = frag.class_name or ref.category
        names |= {c, fragment_class(c)}
    names |= {o.class_name or explicit_asset(o).category for o in spec.objects}
    names |= {"projectile"} if frag.shot() is not None else set()
    names |= {"pusher"} if frag.physics.pushers else set()
    return ["background", "ground", *sorted(names - {"background", "ground"})]


class _Breaker:
    """The on_step hook: watches the trigger and swaps the target for its fragments."""

    def __init__(
        self,
        frag: FragmentationSpec,
        target: int,
        projectile: int | None,
        target_mesh,
        target_mass: float,
        body_kw: dict,
        frng: np.random.Generator,
        gravity: float,
    ):
        self.frag, self.target, self.projectile = frag, target, projectile
        self.mesh, self.mass, self.body_kw, self.frng = target_mesh, target_mass, body_kw, frng
        self.gravity = gravity
        self.threshold = float(draw(frag.fracture.threshold, frng))
        self.break_step: int | None = None
        self.fragments: list = []  # (world index, centre of mass in the target frame, mesh about that centre)
        self.impact_local: np.ndarray | None = None
        self.ignored: list[tuple[int, int]] = []  # fragment pairs whose hulls overlapped at the break
        self._pre: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def remember(self, world: World) -> None:
        """Velocities at the start of the next step (to undo Bullet's whole-body answer to the hit)."""
        for i in (self.target, self.projectile):
            if i is not None and world.alive(i):
                self._pre[i] = world.velocity(i)

    def __call__(self, world: World) -> None:
        if self.break_step is not None:
            if self.ignored and (world.step_count - self.break_step) % RECHECK_STEPS == 0:
                apart = [p for p in self.ignored if not world.penetrating(*p, OVERLAP_TOLERANCE)]
                for p in apart:
                    world.set_collide(*p, True)
                self.ignored = [p for p in self.ignored if p not in apart]
            return
        point = self._triggered(world)
        if point is None:
            self.remember(world)
            return
        T = world.pose(self.target)
        local_impact = (invert(T) @ np.append(point, 1.0))[:3]
        self.impact_local = local_impact
        f = self.frag.fracture
        n = int(draw(f.pieces, self.frng))
        seeds = inside_points(self.mesh, n, self.frng, f.seeds, local_impact, draw(f.spread, self.frng))
        pieces = fracture(self.mesh, seeds, name="fragmentation target")
        v, w = self._pre.get(self.target, world.velocity(self.target))
        total = sum(p.volume for p in pieces)
        world.remove(self.target)
        R = T[:3, :3]
        for p in pieces:
            com = p.mesh.center_mass
            local = p.mesh.copy()
            local.apply_translation(-com)
            body = RigidBody(
                mesh=local,
                pose=T @ pose_matrix(com),
                dynamic=True,
                mass=self.mass * p.volume / total,
                linear_velocity=tuple(v + np.cross(w, R @ com)),
                angular_velocity=tuple(w),
                collision="convex_hull",
                **self.body_kw,
            )
            self.fragments.append((world.add(body), com, local))
        # The hulls of neighbouring pieces of a curved solid overlap; Bullet would blow them apart.
        # Such pairs ignore each other until their hulls have separated (checked in `__call__`).
        idx = [wi for wi, _, _ in self.fragments]
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                if world.penetrating(idx[a], idx[b], OVERLAP_TOLERANCE):
                    world.set_collide(idx[a], idx[b], False)
                    self.ignored.append((idx[a], idx[b]))
        if self.projectile is not None and self.frag.fracture.trigger == "impact":
            vp, wp = self._pre[self.projectile]
            world.set_velocity(self.projectile, vp + np.array([0.0, 0.0, self.gravity * world.dt]), wp)
        self.break_step = world.step_count

    def _triggered(self, world: World) -> np.ndarray | None:
        """World point of the impact when the trigger fires at this step, else None."""
        f = self.frag.fracture
        threshold = self.threshold
        if f.trigger == "impact":
            contacts = world.contacts(self.target, self.projectile)
            touching = [c for c in contacts if c[2] <= 0.0 or c[3] > 0.0]
            if not touching:
                return None
            impulse = sum(c[3] for c in touching) * world.dt / world.settings.substeps
            if impulse < threshold or (threshold > 0 and impulse == threshold):
                return None
            return np.mean([c[0] for c in touching], axis=0)
        pos = world.pose(self.target)[:3, 3]
        v, _ = world.velocity(self.target)
        state = BodyState(pos[None], v[None], np.array([self.mass]), np.array([self.mesh.area / 4.0]))
        force = total_force(world.settings.fields, state, world.since_frame0(world.time))[0]
        return pos if np.linalg.norm(force) > threshold else None


def break_frame(frame_steps: list[int], break_step: int) -> int:
    """First recorded frame at or after the break step (frames are recorded after that step's hook ran)."""
    return next((k for k, s in enumerate(frame_steps) if s >= break_step), len(frame_steps))


def _target(spec: Spec, rng: np.random.Generator, prng: np.random.Generator, cls: dict[str, int]) -> Body:
    """The object that breaks: a watertight asset standing on the ground, its collision margin just touching it."""
    frag = _frag_spec(spec)
    phys = frag.physics
    pool = _targets(spec)
    asset = pool[int(rng.integers(len(pool)))].load()
    if not asset.collision_ok:
        raise FractureError(
            f"generator.fragmentation.targets: {asset.name} is not a closed solid; only watertight "
            f"meshes can be fractured"
        )
    mesh = asset.mesh
    mesh.apply_scale(draw(frag.size, rng))
    rot = Rotation.from_euler("z", draw(frag.yaw, rng), degrees=True)
    x, y = draw(list(frag.position), rng)
    lowest = float((mesh.vertices @ rot.as_matrix().T)[:, 2].min())
    target_class = frag.class_name or asset.category
    mass = body_mass(phys, mesh, rng, prng)
    options = simulation.body_options(phys, prng)
    collision = simulation.collision_for(phys, target_class, asset.collision_ok)
    margin = options["collision_margin"]
    gap = (HULL_MARGIN if margin is None else margin) if collision in ("convex_hull", "convex_decomposition") else 0.0
    pose = pose_matrix((x, y, gap - lowest), rot)  # a margin overlap with the ground would push it up
    friction, restitution = draw(phys.friction, rng), draw(phys.restitution, rng)
    color = asset.base_color if asset.base_color is not None else (0.85, 0.85, 0.8)
    name = asset.category if asset.category not in {o.name for o in spec.objects} else f"{asset.category}_target"
    rigid = RigidBody(
        mesh=mesh,
        pose=pose,
        dynamic=True,
        mass=mass,
        friction=friction,
        restitution=restitution,
        collision=collision,
        **options,
    )
    return Body(
        name,
        rigid,
        cls[target_class],
        Material(asset.category, tuple(color), roughness=0.4, texture=asset.texture),
        smooth=asset.smooth,
    )


def _projectile(
    frag: FragmentationSpec, target: RigidBody, rng: np.random.Generator, prng: np.random.Generator, cls: dict[str, int]
) -> Body | None:
    """The shot aimed at the target (None without one): fast, so with continuous collision detection."""
    p = frag.shot()
    if p is None:
        return None
    mesh = load_source(p.mesh, Path("/"))[0].mesh
    mesh.apply_scale(draw(p.size, rng))
    start = np.array(draw(list(p.start), rng), dtype=np.float64)
    aim = target.pose[:3, 3] + np.array(draw(list(p.aim), rng))
    direction = aim - start
    if not np.linalg.norm(direction) > 0:
        raise ValueError("generator.fragmentation.projectile.start: the projectile starts at its aim point")
    velocity = draw(p.speed, rng) * direction / np.linalg.norm(direction)
    rigid = RigidBody(
        mesh=mesh,
        pose=pose_matrix(start),
        dynamic=True,
        mass=draw(p.mass, rng),
        friction=target.friction,
        restitution=target.restitution,
        collision=p.collision,
        **dict(simulation.body_options(frag.physics, prng), ccd=True, linear_velocity=tuple(velocity)),
    )
    return Body(
        "projectile",
        rigid,
        cls["projectile"],
        Material("projectile", tuple(p.color), roughness=0.3, metallic=1.0),
        smooth=True,
    )


def _inherited(target: RigidBody) -> dict:
    """RigidBody keywords every fragment inherits from the target (all but mesh, pose, mass, velocities, collision)."""
    return dict(
        friction=target.friction,
        restitution=target.restitution,
        rolling_friction=target.rolling_friction,
        linear_damping=target.linear_damping,
        angular_damping=target.angular_damping,
        collision_margin=target.collision_margin,
    )


def _scene_objects(
    bodies: list[Body], ti: int, breaker: _Breaker, result: SimResult, frames: int, fragment_cls: int
) -> list[SceneObject]:
    """Every body's object, with the target split at the break frame into its intact self and its fragments."""
    objects: list[SceneObject] = []
    for i, b in enumerate(bodies):
        if i != ti or breaker.break_step is None:
            objects.append(b.scene_object(result.poses[i], len(objects) + 1))
            continue
        detached = break_frame(result.frame_steps, breaker.break_step)
        shown = np.arange(frames)
        whole = result.poses[ti].copy()
        if detached > 0:  # the intact target, up to the break; afterwards it keeps its last pose, unseen
            whole[detached:] = whole[detached - 1]
            objects.append(b.scene_object(whole, len(objects) + 1, visible=shown < detached))
        for n, (wi, com, piece) in enumerate(breaker.fragments):
            track = result.poses[wi].copy()
            offset = pose_matrix(com)
            for k in range(detached):  # before the break: unseen, in place inside the intact target
                track[k] = whole[k] @ offset
            name = f"{b.name}/fragment_{n:03d}"
            objects.append(
                b.scene_object(
                    track,
                    len(objects) + 1,
                    name=name,
                    mesh=piece,
                    semantic_class=fragment_cls,
                    smooth=False,
                    material=Material(name, b.material.base_color, b.material.roughness, texture=b.material.texture),
                    parent=b.name,
                    detached_from=detached,
                    visible=shown >= detached,
                )
            )
    return objects


def generate(spec: Spec, index: int) -> Scene:
    ds, frag = spec.dataset, _frag_spec(spec)
    phys = frag.physics
    rng = scene_rng(ds.seed, index, STREAM_LAYOUT)
    prng = scene_rng(ds.seed, index, simulation.STREAM_PHYSICS)
    frng = scene_rng(ds.seed, index, STREAM_FRACTURE)
    classes = class_names(spec)
    cls = {name: i for i, name in enumerate(classes)}

    bodies = [ground(frag.ground_size, frag.ground_color, phys, rng, cls)]
    explicit, _ = explicit_bodies(spec, phys, rng, prng, cls)
    bodies += explicit
    ti = len(bodies)
    target = _target(spec, rng, prng, cls)
    bodies.append(target)
    projectile = _projectile(frag, target.rigid, rng, prng, cls)
    pi = None if projectile is None else len(bodies)
    bodies += [projectile] if projectile is not None else []
    breaker = _Breaker(frag, ti, pi, target.mesh, target.rigid.mass, _inherited(target.rigid), frng, phys.gravity)
    fragment_cls = cls[fragment_class(classes[target.semantic_class])]
    bodies, result = simulate(
        bodies,
        len(explicit),
        {0: ti},
        phys,
        "generator.fragmentation.physics",
        ds.fps,
        ds.frames,
        prng,
        cls,
        on_step=breaker,
    )
    return Scene(
        index=index,
        seed=ds.seed,
        fps=ds.fps,
        frames=ds.frames,
        objects=_scene_objects(bodies, ti, breaker, result, ds.frames, fragment_cls),
        cameras=[make_camera(spec, index)],
        lights=[make_sun(spec, index)],
        class_names=classes,
        background_color=tuple(spec.render.background),
    )
