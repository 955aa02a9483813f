"""Dodge task (thesis ch. 2.3.3): objects thrown or flown at a hovering camera, each aimed to hit it.

The camera hovers at ``hover_position`` looking at ``look_at`` with Gaussian jitter of sigma ``jitter``
(position) and ``look_jitter`` (target): independent per frame (as camera.motion "hover") when
``jitter_time`` is 0, else an Ornstein-Uhlenbeck drift with that correlation time and the same stationary
sigma (:func:`hover_noise`). A hovering quadrotor drifts smoothly; independent draws at 30 fps move the
camera ~1.4 cm between frames in a new direction each time (0.4 m/s of shaking), whose parallax and
rotation flow are as large as a far thrown object's own motion.

Each throw starts ``distance`` from the hover position, in a direction ``azimuth`` off the optical axis
and ``elevation`` above it, at ``speed``; the launch velocity is solved in closed form
(worldgen.tasks.throws.aim) so the body's centre passes through the hover position. A parabolic throw
whose target is out of reach from the drawn elevation is launched from the lowest elevation that reaches
it (plus 0.5°). Launch times are rounded to a frame; before its launch a body waits at its launch point.

The flights are simulated by Bullet (one world per throw, with the ground: a body that falls past the
camera lands and tumbles; throws do not collide with each other). Bullet integrates semi-implicitly, x_{n+1} = x_n +
(v_n + g·dt)·dt, which is
the parabola shifted by ½·g·dt·t; the velocity handed to Bullet is therefore v₀ − ½·g·dt, so the
simulated centre lies on the closed-form parabola that the ground truth reports.
Instance ids: 1 ground, 2 backdrop (if any), then the throws in order.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..assets import list_source
from ..physics import PhysicsSettings, RigidBody, run
from ..randomness import draw, scene_rng
from ..scene import Material, Scene, SceneObject
from ..spec import Spec
from ..tasks.throws import aim, closest_approach, min_elevation
from ..tasks.truth import DodgeTruth, Throw
from ..textures import photo_texture, planar_uv
from ..transforms import look_at, pose_matrix
from .common import STREAM_LAYOUT, make_camera, make_sun

BUILTIN = ("ball", "car", "airplane", "quadrotor")
COLORS = {
    "ball": (0.85, 0.2, 0.1),
    "car": (0.1, 0.3, 0.85),
    "airplane": (0.9, 0.85, 0.2),
    "quadrotor": (0.15, 0.15, 0.15),
}
STREAM_HOVER = 20


def _class_of(src: str) -> str:
    return src if src in BUILTIN else list_source(src, Path("/"))[0].category


def class_names(spec: Spec) -> list[str]:
    names = {_class_of(t.object) for t in spec.generator.task().throws}
    return ["background", "ground", "backdrop", *sorted(names - {"background", "ground", "backdrop"})]


def _box(extents, centre) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(centre)
    return m


def builtin_mesh(name: str) -> trimesh.Trimesh:
    """The thesis's four obstacles at their real sizes, x forward, centred on their bounding box."""
    if name == "ball":  # 140 mm diameter
        m = trimesh.creation.icosphere(subdivisions=3, radius=0.07)
    elif name == "car":  # 185 x 95 x 45 mm
        m = trimesh.util.concatenate(
            [_box((0.185, 0.095, 0.028), (0, 0, 0.014)), _box((0.09, 0.08, 0.017), (-0.015, 0, 0.0365))]
        )
    elif name == "airplane":  # 270 x 250 x 160 mm
        body = trimesh.creation.cylinder(radius=0.022, height=0.27, sections=16)
        body.apply_transform(pose_matrix((0, 0, 0.022), Rotation.from_euler("y", 90, degrees=True)))
        m = trimesh.util.concatenate(
            [
                body,
                _box((0.06, 0.25, 0.01), (0.02, 0, 0.022)),
                _box((0.04, 0.1, 0.008), (-0.115, 0, 0.022)),
                _box((0.05, 0.008, 0.16 - 0.022), (-0.11, 0, 0.022 + 0.069)),
            ]
        )
    else:  # quadrotor, 440 x 370 x 160 mm: body, two crossed arms, four rotor discs, legs
        parts = [_box((0.14, 0.1, 0.06), (0, 0, 0.09))]
        for s in (1, -1):
            arm = _box((0.48, 0.02, 0.015), (0, 0, 0.1))
            arm.apply_transform(pose_matrix((0, 0, 0), Rotation.from_euler("z", s * 40, degrees=True)))
            parts.append(arm)
        for sx in (1, -1):
            for sy in (1, -1):
                disc = trimesh.creation.cylinder(radius=0.035, height=0.008, sections=24)
                disc.apply_translation((sx * 0.185, sy * 0.15, 0.116))
                parts.append(disc)
        parts += [_box((0.01, 0.01, 0.1), (sx * 0.05, sy * 0.04, 0.01)) for sx in (1, -1) for sy in (1, -1)]
        m = trimesh.util.concatenate(parts)
    m.apply_translation(-(m.bounds[0] + m.bounds[1]) / 2)
    return m


def _mesh(t, rng: np.random.Generator) -> tuple[trimesh.Trimesh, Material, bool]:
    if t.object in BUILTIN:
        return builtin_mesh(t.object), Material(t.object, COLORS[t.object], 0.5), t.object == "ball"
    refs = list_source(t.object, Path("/"))
    asset = refs[int(rng.integers(len(refs)))].load()
    mesh = asset.mesh
    mesh.apply_scale(float(draw(t.size, rng)) if t.size is not None else 0.3)
    mesh.apply_translation(-(mesh.bounds[0] + mesh.bounds[1]) / 2)
    color = asset.base_color or (0.8, 0.5, 0.2)
    return mesh, Material(asset.name, tuple(color), 0.5, texture=asset.texture), asset.smooth


def generate(spec: Spec, index: int) -> Scene:
    d, ds = spec.generator.task(), spec.dataset
    rng = scene_rng(ds.seed, index, STREAM_LAYOUT)
    frames, fps = ds.frames, ds.fps
    classes = class_names(spec)
    cls = {n: i for i, n in enumerate(classes)}
    hover = np.array(draw(list(d.hover_position), rng), dtype=np.float64)
    target = np.array(draw(list(d.look_at), rng), dtype=np.float64)
    fwd = target - hover
    fwd[2] = 0.0
    if np.linalg.norm(fwd) < 1e-9:
        raise ValueError("generator.dodge: look_at must not be straight above or below hover_position")
    fwd /= np.linalg.norm(fwd)
    left = np.cross([0.0, 0.0, 1.0], fwd)

    ground_mesh = _box((d.ground_size, d.ground_size, 0.2), (0, 0, -0.1))
    static = lambda P: np.repeat(P[None], frames, axis=0)  # noqa: E731
    objects = [
        SceneObject(
            "ground",
            ground_mesh,
            static(np.eye(4)),
            1,
            cls["ground"],
            Material("ground", tuple(draw(list(d.ground_color), rng)), 0.9),
        )
    ]
    if d.backdrop:
        path, mean = photo_texture("brick")
        wall = planar_uv(_box((16.0, 0.1, 6.0), (0, 0, 3.0)), (0, 2), 2.0)
        P = np.eye(4)
        P[:3, :3] = np.stack([-left, fwd, [0.0, 0.0, 1.0]], axis=1)
        P[:3, 3] = hover + 8.0 * fwd
        P[2, 3] = 0.0
        objects.append(
            SceneObject("backdrop", wall, static(P), 2, cls["backdrop"], Material("backdrop", mean, 0.9, texture=path))
        )

    throws = []
    t_end = (frames - 1) / fps
    for k, t in enumerate(d.throws):
        mesh, material, smooth = _mesh(t, rng)
        speed, dist = float(draw(t.speed, rng)), float(draw(t.distance, rng))
        az, el = math.radians(float(draw(t.azimuth, rng))), math.radians(float(draw(t.elevation, rng)))
        linear = t.trajectory == "linear" or (t.trajectory == "auto" and t.object == "quadrotor")
        g = np.zeros(3) if linear else np.array([0.0, 0.0, -d.gravity])
        if not linear:
            el = max(el, min_elevation(dist, speed, d.gravity) + math.radians(0.5))
        direction = math.cos(el) * (math.cos(az) * fwd + math.sin(az) * left) + math.sin(el) * np.array([0, 0, 1.0])
        p0 = hover + dist * direction
        v, _ = aim(p0, hover, speed, g)
        f0 = int(round(float(draw(t.launch_time, rng)) * fps))
        t0 = f0 / fps
        heading = (
            Rotation.from_euler("z", math.atan2(v[1], v[0]))
            if t.object != "ball"
            else Rotation.random(random_state=rng)
        )
        spin = rng.normal(0.0, 4.0, 3) if t.object in ("ball", "car") else np.zeros(3)
        poses = np.repeat(pose_matrix(p0, heading)[None], frames, axis=0)
        if f0 < frames:
            poses[f0:] = _fly(mesh, pose_matrix(p0, heading), v, spin, g, d, frames - f0, fps)
        iid = len(objects) + 1
        objects.append(
            SceneObject(
                f"{t.object if t.object in BUILTIN else 'thrown'}_{k}",
                mesh,
                poses,
                iid,
                cls[_class_of(t.object)],
                material,
                dynamic=True,
                smooth=smooth,
            )
        )
        tc, pc, dc = closest_approach(p0, v, g, t0, hover, max(t_end, t0) + 2 * dist / speed)
        throws.append(
            Throw(
                instance_id=iid,
                name=objects[-1].name,
                launch_time=t0,
                launch_position=p0,
                launch_velocity=v,
                gravity=g,
                closest_time=tc,
                closest_point=pc,
                closest_distance=dc,
                hit=dc <= d.body_radius,
            )
        )

    camera = make_camera(spec, index)
    hrng = scene_rng(ds.seed, index, STREAM_HOVER)
    sigma, look_sigma = float(draw(d.jitter, hrng)), float(draw(d.look_jitter, hrng))
    noise = hover_noise(hrng, frames, float(d.jitter_time) * fps)
    poses = np.stack([look_at(hover + sigma * n[0], target + look_sigma * n[1]) for n in noise])
    truth = DodgeTruth(throws=throws, hover_position=hover, body_radius=d.body_radius)
    return Scene(
        index=index,
        seed=ds.seed,
        fps=fps,
        frames=frames,
        objects=objects,
        cameras=[dataclasses.replace(camera, poses=poses)],
        lights=[make_sun(spec, index)],
        class_names=classes,
        background_color=tuple(spec.render.background),
        task=truth,
    )


def hover_noise(rng: np.random.Generator, frames: int, correlation_frames: float) -> np.ndarray:
    """(frames, 2, 3) unit-variance hover noise (position, target): independent standard normals when
    ``correlation_frames`` is 0, else the stationary AR(1) n_t = a n_{t-1} + sqrt(1 - a²) z_t, a =
    exp(-1 / correlation_frames), started from its stationary law (the same draws z, so the marginal sigma is
    unchanged)."""
    z = rng.normal(0.0, 1.0, size=(frames, 2, 3))
    if correlation_frames <= 0:
        return z
    a = math.exp(-1.0 / correlation_frames)
    out = np.empty_like(z)
    out[0] = z[0]
    for t in range(1, frames):
        out[t] = a * out[t - 1] + math.sqrt(1.0 - a * a) * z[t]
    return out


def _fly(mesh, pose, v, spin, g, d, frames: int, fps: float) -> np.ndarray:
    """Bullet poses of one throw from its launch (frame 0 here), with the ground; see the module docstring."""
    steps = max(1, math.ceil((1.0 / fps) / d.timestep - 1e-9))
    dt = 1.0 / fps / steps
    ground = RigidBody(
        mesh=_box((d.ground_size, d.ground_size, 0.2), (0, 0, 0)),
        pose=pose_matrix((0, 0, -0.1)),
        dynamic=False,
        collision="box",
    )
    body = RigidBody(
        mesh=mesh,
        pose=pose,
        dynamic=True,
        mass=0.2,
        collision="convex_hull",
        linear_velocity=tuple(v - 0.5 * g * dt),
        angular_velocity=tuple(spin),
        angular_damping=0.0,
        ccd=True,
    )
    settings = PhysicsSettings(gravity=tuple(g), timestep=dt)
    return run([ground, body], settings, frames, fps).poses[1]
