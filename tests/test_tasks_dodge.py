"""Dodge task: every throw reaches a still camera; closed form against the Bullet flight; imo_mask; the aim."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SPECS

from worldgen.generators import generate_scene
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.spec import load_spec
from worldgen.tasks import add_task_outputs
from worldgen.tasks.throws import AimError, aim, closest_approach

OBJECTS = ["ball", "car", "airplane", "quadrotor"]


def _spec(*extra):
    throws = ", ".join(f'{{object="{o}", launch_time={0.1 * k:.1f}}}' for k, o in enumerate(OBJECTS))
    return load_spec(
        SPECS / "dodge.toml",
        [f"generator.dodge.throws=[{throws}]", "dataset.frames=45", "camera.resolution=[64,48]", *extra],
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_throw_hits_a_still_camera(seed):
    scene = generate_scene(_spec(f"dataset.seed={seed}"), 0)
    task = scene.task
    t = np.arange(scene.frames) / scene.fps
    for throw in task.throws:
        obj = next(o for o in scene.objects if o.instance_id == throw.instance_id)
        # the closed form passes within the body radius of the hover position ...
        assert throw.hit and throw.closest_distance <= task.body_radius
        assert np.linalg.norm(throw.position(throw.closest_time) - task.hover_position) <= task.body_radius
        # ... and the simulated (Bullet) flight follows it to within 1 cm until the closest approach
        flying = t <= throw.closest_time
        err = np.linalg.norm(obj.poses[flying, :3, 3] - throw.position(t[flying]), axis=1)
        assert err.max() <= 0.01
        # the nearest simulated frame comes within the body radius plus one frame of travel
        speed = np.linalg.norm(throw.launch_velocity) + np.linalg.norm(throw.gravity) * throw.closest_time
        sim = np.linalg.norm(obj.poses[:, :3, 3] - task.hover_position, axis=1).min()
        assert sim <= task.body_radius + speed / scene.fps / 2
        # thesis ranges: 4.8-6 m away, 4.5-8 m/s
        assert 4.8 - 1e-9 <= np.linalg.norm(throw.launch_position - task.hover_position) <= 6.0 + 1e-9
        assert 4.5 - 1e-9 <= np.linalg.norm(throw.launch_velocity) <= 8.0 + 1e-9
    kinds = {th.name.split("_")[0]: np.linalg.norm(th.gravity) for th in task.throws}
    assert kinds["quadrotor"] == 0.0 and kinds["ball"] > 0  # flown in a line; thrown on a parabola


def test_real_sizes():
    from worldgen.generators.dodge import builtin_mesh

    sizes = {
        "ball": (0.14, 0.14, 0.14),
        "car": (0.185, 0.095, 0.045),
        "airplane": (0.27, 0.25, 0.16),
        "quadrotor": (0.44, 0.37, 0.16),
    }
    for name, ext in sizes.items():
        assert np.allclose(sorted(builtin_mesh(name).extents), sorted(ext), atol=0.003), name


def test_aim_closed_form():
    rng = np.random.default_rng(0)
    g = np.array([0.0, 0.0, -9.81])
    for _ in range(50):
        p0, c = rng.uniform(-5, 5, 3), rng.uniform(-5, 5, 3)
        s = rng.uniform(4.5, 20.0)
        try:
            v, T = aim(p0, c, s, g)
        except AimError:
            d = c - p0
            b = d @ g + s * s
            assert b * b - (g @ g) * (d @ d) < 0  # truly out of reach
            continue
        assert abs(np.linalg.norm(v) - s) < 1e-9
        assert np.linalg.norm(p0 + v * T + 0.5 * g * T * T - c) < 1e-9
    with pytest.raises(AimError, match="out of reach"):
        aim(np.zeros(3), np.array([20.0, 0, 0]), 4.5, g)


def test_closest_approach_and_hit_flag_when_the_robot_moves():
    g = np.array([0.0, 0.0, -9.81])
    p0, c = np.array([0.0, 5.0, 2.0]), np.array([0.0, 0.0, 1.5])
    v, T = aim(p0, c, 8.0, g)
    tc, pc, dc = closest_approach(p0, v, g, 0.0, c, 3.0)
    assert abs(tc - T) < 1e-9 and dc < 1e-9
    moved = c + np.array([0.5, 0.0, 0.0])  # a robot that side-steps 0.5 m
    tc2, pc2, dc2 = closest_approach(p0, v, g, 0.0, moved, 3.0)
    ts = np.linspace(0, 3.0, 300001)  # dense sampling agrees with the cubic's root
    dense = np.linalg.norm(p0 + np.outer(ts, v) + 0.5 * np.outer(ts**2, g) - moved, axis=1)
    assert abs(dc2 - dense.min()) < 1e-6 and abs(tc2 - ts[dense.argmin()]) < 1e-4
    assert dc2 > 0.15  # would miss a body of 15 cm radius


def test_imo_mask_is_the_thrown_objects():
    spec = _spec("dataset.frames=34", "camera.resolution=[96,72]")
    scene = generate_scene(spec, 0)
    frames = RaycastRenderer().render(scene, 0, {"depth", "instance"})
    add_task_outputs(scene, 0, frames)
    ids = [t.instance_id for t in scene.task.throws]
    seen = 0
    for arrays in frames:
        assert np.array_equal(arrays["imo_mask"], np.isin(arrays["instance"], ids))
        seen += arrays["imo_mask"].any()
    assert seen >= 5  # the throws are in view for a good part of the sequence
    assert math.isclose(scene.task.throws[1].launch_time, 0.1, abs_tol=1 / scene.fps)


def test_hover_drifts_smoothly_with_jitter_time():
    """jitter_time > 0: the same marginal sigma as independent draws, but frame-to-frame steps of a fraction of
    it (a hovering robot drifts; independent draws shake it by sqrt(2) sigma every frame)."""
    from worldgen.generators.dodge import hover_noise

    rng = np.random.default_rng(0)
    iid, smooth = hover_noise(rng, 20000, 0.0), hover_noise(np.random.default_rng(0), 20000, 30.0)
    np.testing.assert_array_equal(iid, np.random.default_rng(0).normal(0.0, 1.0, size=(20000, 2, 3)))
    assert abs(float(smooth.std()) - 1.0) < 0.1
    step = float(np.diff(smooth, axis=0).std())
    assert abs(step - math.sqrt(2 * (1 - math.exp(-1 / 30)))) < 0.02  # 0.26 sigma, against sqrt(2) for iid

    still = generate_scene(_spec("generator.dodge.jitter_time=1.0"), 0).cameras[0].poses
    shaky = generate_scene(_spec("generator.dodge.jitter_time=0.0"), 0).cameras[0].poses
    moves = [float(np.linalg.norm(np.diff(p[:, :3, 3], axis=0), axis=1).mean()) for p in (still, shaky)]
    assert moves[0] < 0.35 * moves[1]
