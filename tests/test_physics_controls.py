"""Physics controls: exact stepping, fields, impulses, pushers, settling, collision shapes, and the pile wiring.

Closed forms used: Bullet integrates with semi-implicit Euler (x_n = x_0 - g h^2 n(n+1)/2 for internal
step h); quadratic drag towards a wind speed u has x(t) = u t - ln(1 + k u t) / k; linear drag
v(t) = v0 exp(-c t / m); an impulse J at r gives dv = J/m and dw = I^-1 (r x J).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from worldgen import forcefields as ff
from worldgen.asset_library import make
from worldgen.assets import normalise
from worldgen.generators import generate_scene
from worldgen.physics import KinematicPath, PhysicsError, PhysicsSettings, Push, RigidBody, Settle, run, simulate
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.spec import SpecError, load_spec
from worldgen.transforms import pose_matrix, transform_points

G = 9.81


def ground(**kw):
    return RigidBody(
        trimesh.creation.box(extents=(6.0, 6.0, 1.0)), pose_matrix((0, 0, -0.5)), dynamic=False, collision="box", **kw
    )


def ball(pos, radius=0.05, **kw):
    return RigidBody(
        trimesh.creation.icosphere(subdivisions=3, radius=radius), pose_matrix(pos), collision="sphere", **kw
    )


@pytest.mark.parametrize("timestep, substeps", [(1 / 240, 1), (1 / 240, 4), (1 / 100, 5)])
def test_timestep_and_substeps_are_honoured_exactly(timestep, substeps):
    fps = 10.0
    poses = simulate([ball((0, 0, 10.0))], PhysicsSettings(timestep=timestep, substeps=substeps), 11, fps)
    h = timestep / substeps
    n = np.round(np.arange(11) / fps / h)  # internal steps at each frame
    np.testing.assert_allclose(poses[0, :, 2, 3], 10.0 - G * h * h * n * (n + 1) / 2, rtol=0, atol=1e-9)


def test_wind_blows_a_light_body_along_its_direction_as_quadratic_drag():
    u, radius = 4.0, 0.05
    wind = ff.Wind(direction=(0.0, 1.0, 0.0), strength=ff.Keyed.constant(u))
    out = {}
    for mass in (0.01, 0.1):
        b = ball((0, 0, 1.0), radius, mass=mass)
        poses = simulate([b], PhysicsSettings(gravity=(0, 0, 0), timestep=1 / 1000, fields=(wind,)), 11, 20.0)
        out[mass] = poses[0, :, :3, 3]
        area = b.mesh.area / 4.0
        k = 0.5 * ff.AIR_DENSITY * 1.0 * area / mass
        t = np.arange(11) / 20.0
        expected = u * t - np.log1p(k * u * t) / k  # the ODE's exact solution
        np.testing.assert_allclose(out[mass][:, 1], expected, rtol=0.03, atol=5e-4)
        x = v = 0.0  # and Bullet's own scheme (semi-implicit Euler, force from the step's start) to rounding
        discrete = [0.0]
        for n in range(1, 501):
            v += 1e-3 * k * (u - v) * abs(u - v)
            x += 1e-3 * v
            if n % 50 == 0:
                discrete.append(x)
        np.testing.assert_allclose(out[mass][:, 1], discrete, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out[mass][:, [0, 2]], [[0.0, 1.0]] * 11, atol=1e-12)  # only along the wind
    assert out[0.01][-1, 1] > 3 * out[0.1][-1, 1] > 0  # the light one is blown further


def test_drag_vortex_and_attractor_closed_forms():
    m, c = 0.5, 0.2
    drag = ff.Drag(strength=ff.Keyed.constant(c))
    p = simulate(
        [ball((0, 0, 0), mass=m, linear_velocity=(1.0, 0, 0))],
        PhysicsSettings(gravity=(0, 0, 0), timestep=1 / 2000, fields=(drag,)),
        11,
        10.0,
    )
    t = np.arange(11) / 10.0
    np.testing.assert_allclose(p[0, :, 0, 3], m / c * (1 - np.exp(-c * t / m)), rtol=2e-3)  # integral of v0 e^(-ct/m)
    # an attractor at 2 m pulls with a constant 1.5 m/s^2: x = a t^2 / 2 (semi-implicit Euler: n(n+1)/2 h^2)
    pull = ff.Attractor(point=(2.0, 0.0, 0.0), strength=ff.Keyed.constant(1.5))
    q = simulate(
        [ball((0, 0, 0), mass=m)], PhysicsSettings(gravity=(0, 0, 0), timestep=1 / 1000, fields=(pull,)), 6, 10.0
    )
    n = np.arange(6) * 100
    np.testing.assert_allclose(q[0, :, 0, 3], 1.5 * 1e-6 * n * (n + 1) / 2, atol=1e-9)
    # a repeller (negative strength) pushes away; a region outside the body does nothing
    far = ff.Attractor(
        point=(2.0, 0, 0), strength=ff.Keyed.constant(-1.5), region=ff.Region("sphere", (2.0, 0, 0), 0.5)
    )
    push = ff.Attractor(point=(2.0, 0, 0), strength=ff.Keyed.constant(-1.5))
    r = simulate([ball((0, 0, 0)), ball((0, 1.0, 0))], PhysicsSettings(gravity=(0, 0, 0), fields=(far,)), 3, 10.0)
    np.testing.assert_array_equal(r[:, -1, :3, 3], [[0, 0, 0], [0, 1.0, 0]])
    s = simulate([ball((0, 0, 0))], PhysicsSettings(gravity=(0, 0, 0), fields=(push,)), 3, 10.0)
    assert s[0, -1, 0, 3] < 0
    # a vortex about z turns a body at +x towards +y (right-handed)
    vortex = ff.Vortex(strength=ff.Keyed.constant(2.0))
    v = simulate([ball((1.0, 0, 0))], PhysicsSettings(gravity=(0, 0, 0), fields=(vortex,)), 3, 10.0)
    assert v[0, -1, 1, 3] > 0.01 and abs(v[0, -1, 2, 3]) < 1e-12


def test_keyed_strength_and_turbulence():
    key = ff.Keyed((0.0, 1.0, 2.0), (0.0, 4.0, 4.0))
    assert [key(t) for t in (-1.0, 0.5, 1.5, 5.0)] == [0.0, 2.0, 4.0, 4.0]
    gusty = ff.Wind(strength=ff.Keyed.constant(5.0), turbulence=0.3, seed=4)
    pts = np.random.default_rng(0).uniform(-2, 2, size=(200, 3))
    u = gusty.air_velocity(pts, 0.7)
    assert np.all(np.isfinite(u)) and np.std(u[:, 0]) > 0.1  # varies in space
    assert abs(np.mean(u[:, 0]) - 5.0) < 1.0  # around the mean wind
    np.testing.assert_array_equal(
        u, ff.Wind(strength=ff.Keyed.constant(5.0), turbulence=0.3, seed=4).air_velocity(pts, 0.7)
    )


def test_impulse_at_a_point_gives_exact_linear_and_angular_velocity():
    box = trimesh.creation.box(extents=(0.4, 0.2, 0.1))
    m = 2.0
    J, r = np.array([0.0, 1.0, 0.0]), np.array([0.2, 0.0, 0.0])  # at the +x face centre, sideways
    body = RigidBody(box, np.eye(4), mass=m, angular_damping=0.0)
    res = run(
        [body], PhysicsSettings(gravity=(0, 0, 0), timestep=1 / 1000, pushes=(Push(0, 0, tuple(J), tuple(r)),)), 3, 10.0
    )
    Izz = m / 12 * (0.4**2 + 0.2**2)
    w = np.cross(r, J)[2] / Izz
    for k in (1, 2):
        t = k / 10.0
        np.testing.assert_allclose(res.poses[0, k, :3, 3], J / m * t, atol=1e-9)
        angle = Rotation.from_matrix(res.poses[0, k, :3, :3]).as_rotvec()
        np.testing.assert_allclose(angle, [0, 0, w * t], atol=1e-6)


def test_kinematic_pusher_follows_its_path_and_pushes():
    path = KinematicPath(np.array([0.0, 1.0]), np.array([[-0.5, 0.0, 0.05], [0.3, 0.0, 0.05]]))
    pusher = RigidBody(
        trimesh.creation.box(extents=(0.1, 0.3, 0.1)),
        pose_matrix((-0.5, 0.0, 0.05)),
        mass=1000.0,
        collision="box",
        path=path,
    )
    box = RigidBody(
        trimesh.creation.box(extents=(0.1, 0.1, 0.1)),
        pose_matrix((0.0, 0.0, 0.05 + 1e-3)),
        mass=0.2,
        collision="box",
        friction=0.3,
    )
    poses = simulate([ground(), pusher, box], PhysicsSettings(timestep=1 / 480), 21, 20.0)
    t = np.arange(21) / 20.0
    np.testing.assert_allclose(poses[1, :, 0, 3], -0.5 + 0.8 * np.clip(t, 0, 1), atol=1e-9)  # exactly on its path
    np.testing.assert_allclose(poses[1, :, :3, :3], np.broadcast_to(np.eye(3), (21, 3, 3)), atol=1e-9)
    assert poses[2, -1, 0, 3] > 0.2  # pushed along +x, ahead of the pusher's face
    assert poses[2, -1, 0, 3] >= poses[1, -1, 0, 3] + 0.1 - 5e-3


def test_settle_then_record():
    bodies = [
        ground(),
        ball((0, 0, 0.5), restitution=0.5, rolling_friction=0.01),
        ball((0.3, 0, 0.8), restitution=0.5, rolling_friction=0.01),
    ]
    s = PhysicsSettings(timestep=1 / 240, settle=Settle(speed=0.01, angular_speed=0.1, hold=0.2, timeout=5.0))
    res = run(bodies, s, 3, 24.0)
    assert res.settled and res.start_step > 0.5 * 240  # the bounces take a while
    v = np.linalg.norm(np.diff(res.poses[1:, :, :3, 3], axis=1), axis=2) * 24.0
    assert v.max() < 0.01
    assert res.frame_steps == [res.start_step + 10 * k for k in range(3)]
    with pytest.raises(PhysicsError, match="not a dynamic"):
        run(bodies, PhysicsSettings(pushes=(Push(0, 0, (1, 0, 0)),)), 2, 24.0)


def _rest_height(collision):
    cup, _ = make("cup", 0)
    cup = normalise(cup, 0.3, "cup")
    lowest = -cup.vertices[:, 2].min()
    bodies = [
        ground(),
        RigidBody(cup, pose_matrix((0, 0, lowest + 1e-3)), dynamic=False, collision=collision),
        ball((0.0, 0.0, 0.6), radius=0.03, restitution=0.0),
    ]
    poses = simulate(bodies, PhysicsSettings(timestep=1 / 480), 13, 8.0)
    return poses[2, -1, 2, 3], float(cup.vertices[:, 2].max() + lowest)


def test_concave_collision_lets_a_ball_fall_into_a_cup():
    inside, rim = _rest_height("mesh")  # static: exact triangle mesh
    on_hull, _ = _rest_height("convex_hull")
    assert inside < 0.5 * rim and on_hull > rim
    cup, _ = make("cup", 0)
    cup = normalise(cup, 0.3, "cup")
    lowest = -cup.vertices[:, 2].min()
    dyn = RigidBody(cup, pose_matrix((0, 0, lowest + 2e-3)), mass=1.0, collision="convex_decomposition")
    poses = simulate(
        [ground(), dyn, ball((0, 0, 0.6), radius=0.03, restitution=0.0, mass=0.01)],
        PhysicsSettings(timestep=1 / 480),
        13,
        8.0,
    )
    assert poses[2, -1, 2, 3] < 0.5 * (cup.vertices[:, 2].max() + lowest)  # V-HACD parts: the ball is inside


def test_cylinder_shape_rests_on_its_base():
    mesh = trimesh.creation.cylinder(radius=0.1, height=0.3, sections=16)
    poses = simulate(
        [ground(), RigidBody(mesh, pose_matrix((0, 0, 0.2)), collision="cylinder")],
        PhysicsSettings(timestep=1 / 480),
        9,
        8.0,
    )
    assert abs(poses[1, -1, 2, 3] - 0.15) < 2e-3


PILE = """
[dataset]
name = "controls"
seed = 5
scenes = 1
frames = 4
fps = 24

[generator]
kind = "pile"

[generator.pile]
count = 6
assets = ["primitive:cube", "primitive:cylinder", "library:rock:3", "library:box:2"]
size = 0.15
drop_height = { uniform = [0.05, 0.3] }
spread = 0.15

[generator.pile.physics]
timestep = 0.004166666666666667
record = "settled"
collision_margin = 0.002
rolling_friction = 0.002
friction = 0.6
settle = { speed = 0.005, angular_speed = 0.05, hold = 0.25, timeout = 8.0 }
{extra}

[camera]
resolution = [64, 48]
fov = 50
motion = "static"

[camera.static]
position = [0.9, -0.9, 0.8]
look_at = [0.0, 0.0, 0.05]
"""


def pile_spec(tmp_path, extra="", name="pile.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(PILE).replace("{extra}", textwrap.dedent(extra)))
    return load_spec(path)


def _hull_depth(hull_a, hull_b):
    eq = ConvexHull(hull_b.vertices).equations
    return float((-(hull_a.vertices @ eq[:, :3].T + eq[:, 3]).max(axis=1)).max())


def test_settled_pile_has_no_interpenetration_beyond_the_margin(tmp_path):
    spec = pile_spec(tmp_path)
    scene = generate_scene(spec, 0)
    dyn = [o for o in scene.objects if o.dynamic]
    assert len(dyn) == 6
    margin = 0.002
    for o in dyn:  # settled: nothing moves between the recorded frames
        np.testing.assert_allclose(o.poses[-1][:3, 3], o.poses[0][:3, 3], atol=3e-3)
        assert transform_points(o.poses[0], o.mesh.vertices)[:, 2].min() >= -margin
    hulls = [o.mesh.convex_hull.copy().apply_transform(o.poses[-1]) for o in dyn]
    for i, a in enumerate(hulls):
        for j, b in enumerate(hulls):
            if i != j and np.all(a.bounds[0] <= b.bounds[1]) and np.all(b.bounds[0] <= a.bounds[1]):
                assert _hull_depth(a, b) <= margin, f"{dyn[i].name} and {dyn[j].name} interpenetrate"


def test_pile_is_deterministic_in_process_and_across_processes(tmp_path):
    spec = pile_spec(tmp_path, '[[generator.pile.physics.fields]]\ntype = "wind"\nstrength = 1.0\nturbulence = 0.5\n')
    a = np.stack([o.poses for o in generate_scene(spec, 0).objects])
    b = np.stack([o.poses for o in generate_scene(spec, 0).objects])
    assert a.tobytes() == b.tobytes()
    out = tmp_path / "poses.npy"
    code = (
        "import numpy as np; from worldgen.spec import load_spec; from worldgen.generators import generate_scene; "
        f"s = generate_scene(load_spec({str(tmp_path / 'pile.toml')!r}), 0); "
        f"np.save({str(out)!r}, np.stack([o.poses for o in s.objects]))"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)
    assert np.load(out).tobytes() == a.tobytes()


def test_wind_in_a_pile_spec_moves_the_light_object(tmp_path):
    extra = """
    [[generator.pile.physics.fields]]
    type = "wind"
    direction = [0.0, 1.0, 0.0]
    strength = 12.0
    keys = [[0.0, 0.0], [0.02, 1.0]]   # off while settling, then on
    """
    calm = generate_scene(pile_spec(tmp_path, "mass = 0.02\n", "calm.toml"), 0)
    windy = generate_scene(pile_spec(tmp_path, "mass = 0.02\n" + extra, "windy.toml"), 0)
    for o in calm.objects:  # settled and no wind: nothing moves
        np.testing.assert_allclose(o.poses[-1][:3, 3], o.poses[0][:3, 3], atol=3e-3)
    moved = np.array([o.poses[-1][:3, 3] - o.poses[0][:3, 3] for o in windy.objects if o.dynamic])
    assert moved[:, 1].max() > 0.02 and np.all(moved[:, 1] > -2e-3)  # blown along +y, nothing against the wind
    assert np.all(np.abs(moved[:, 0]) < np.abs(moved[:, 1]) + 0.02)


def test_scripted_push_moves_the_object_and_ground_truth_flow_shows_it(tmp_path):
    push = """
    [[generator.pile.physics.pushes]]
    frame = 1
    object = 0
    impulse = [0.0, 0.12, 0.03]
    point = [0.0, 0.0, 0.0]
    """
    calm = generate_scene(pile_spec(tmp_path, "", "calm.toml"), 0)
    pushed = generate_scene(pile_spec(tmp_path, push, "pushed.toml"), 0)
    target = next(o for o in pushed.objects if o.dynamic)  # dropped object 0
    before = next(o for o in calm.objects if o.name == target.name)
    np.testing.assert_array_equal(target.poses[:2], before.poses[:2])  # nothing happens until frame 1
    step = target.poses[2][:3, 3] - target.poses[1][:3, 3]
    assert step[1] > 5e-3 and np.linalg.norm(before.poses[2][:3, 3] - before.poses[1][:3, 3]) < 1e-3
    frames = RaycastRenderer().render(pushed, 0, {"instance", "flow_fw"})
    inst = frames[1]["instance"]
    mask = (inst == target.instance_id) & frames[1]["flow_fw_valid"]
    others = (inst > 1) & (inst != target.instance_id) & frames[1]["flow_fw_valid"]
    assert mask.sum() > 5
    flow = frames[1]["flow_fw"]
    assert np.median(np.linalg.norm(flow[mask], axis=1)) > 0.5  # pixels: the pushed object moves in the image
    assert np.abs(frames[0]["flow_fw"][frames[0]["flow_fw_valid"]]).max() < 0.05  # settled: still before the push
    if others.any():  # whatever it does not hit stays put
        assert np.median(np.linalg.norm(flow[others], axis=1)) < 0.05


def test_pusher_in_a_spec_is_a_scene_object(tmp_path):
    extra = """
    [[generator.pile.physics.pushers]]
    shape = "box"
    size = [0.06, 0.4, 0.1]
    path = [{ frame = 0, position = [-0.5, 0.0, 0.05] }, { frame = 3, position = [-0.2, 0.0, 0.05] }]
    """
    scene = generate_scene(pile_spec(tmp_path, extra), 0)
    (pusher,) = [o for o in scene.objects if o.name == "pusher_0"]
    assert scene.class_names[pusher.semantic_class] == "pusher"
    np.testing.assert_allclose(pusher.poses[:, 0, 3], [-0.5, -0.4, -0.3, -0.2], atol=1e-9)


def test_bad_physics_specs_name_the_key(tmp_path):
    with pytest.raises(SpecError, match=r"pushes\[0\].object: index 9 but a scene may have only 6"):
        pile_spec(tmp_path, "pushes = [{ frame = 0, object = 9, impulse = [1, 0, 0] }]\n")
    with pytest.raises(SpecError, match=r"generator.pile.physics: collision 'mesh'"):
        pile_spec(tmp_path, 'collision = "mesh"\n')
    with pytest.raises(SpecError, match=r"fields\[0\]"):
        pile_spec(tmp_path, '[[generator.pile.physics.fields]]\ntype = "tornado"\n')
