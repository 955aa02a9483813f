"""Event camera: analytic event counts, polarity and timing of a moving edge; silence; refractory; noise rates."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from worldgen.renderers.raycast import RaycastRenderer
from worldgen.scene import Camera, Light, Material, Scene, SceneObject
from worldgen.sensors import events as ev
from worldgen.sensors import pipeline, timing
from worldgen.spec.sensors import EventSpec
from worldgen.transforms import pose_matrix

W, H, F_PX, FPS = 40, 20, 40.0, 10.0
QUIET = dict(sigma_thres=0.0, refractory_period_s=0.0, leak_rate_hz=0.0, shot_noise_rate_hz=0.0)


def plate(name, iid, color, poses, x_range=(-50.0, 50.0)) -> SceneObject:
    x0, x1 = x_range
    mesh = trimesh.Trimesh(
        [[x0, -50, 0], [x1, -50, 0], [x1, 50, 0], [x0, 50, 0]], [[0, 1, 2], [0, 2, 3]], process=False
    )
    return SceneObject(name, mesh, poses, iid, 1, Material(name, base_color=(color,) * 3))


def edge_scene(shift: float, frames: int = 2) -> Scene:
    """A bright plate at z = 3 and a dark one at z = 2 whose right edge (x = -0.6 at frame 0) moves right by
    ``shift`` metres per frame; the camera sits at the origin looking along +z, lit head-on."""
    K = np.array([[F_PX, 0, W / 2], [0, F_PX, H / 2], [0, 0, 1.0]])
    cam = Camera("dvs", W, H, K, np.repeat(np.eye(4)[None], frames, 0))
    bright = plate("bright", 1, 0.8, np.repeat(pose_matrix((0, 0, 3.0))[None], frames, 0))
    dark = plate("dark", 2, 0.2, np.stack([pose_matrix((shift * f, 0, 2.0)) for f in range(frames)]), (-50.0, -0.6))
    sun = Light("sun", color=(1.0, 1.0, 1.0), power=1.5, direction=(0.0, 0.0, 1.0))  # Lambert factor 0.25 + 0.5
    return Scene(0, 0, FPS, frames, [bright, dark], [cam], [sun], class_names=["background", "thing"])


def stream(scene, e: EventSpec, counts, seed=0):
    return pipeline.event_stream(scene, 0, e, RaycastRenderer(), np.random.default_rng(seed), counts)


def test_moving_edge_gives_the_analytic_number_polarity_and_timing_of_events():
    shift = 0.5  # metres at depth 2: 10 px per frame
    scene = edge_scene(shift)
    e = EventSpec(**QUIET)
    r = RaycastRenderer().render(scene, 0, {"instance", "rgb", "flow_fw"})
    counts = timing.adaptive_counts([r[0]["flow_fw"]], [r[0]["flow_fw_valid"]], 1.0, 64)
    assert counts == [10]  # exact flow of the edge: 10 px -> 10 sub-frames of <= 1 px
    x, y, t, p = stream(scene, e, counts)[0]
    flipped = (r[0]["instance"] == 1) & (r[1]["instance"] == 2)  # bright -> dark between the frames
    assert flipped.sum() == 10 * H
    bright, dark = (float(np.float32(c * 0.75)) for c in (0.8, 0.2))  # rendered linear grey levels
    assert np.allclose(r[0]["rgb"][flipped][0], bright) and np.allclose(r[1]["rgb"][flipped][0], dark)
    per_pixel = math.floor(math.log((bright + e.log_eps) / (dark + e.log_eps)) / e.neg_thres)
    assert per_pixel == 6
    assert len(t) == per_pixel * flipped.sum() and (p == -1).all()  # darker: OFF events only
    hits = np.zeros((H, W), int)
    np.add.at(hits, (y, x), 1)
    assert np.array_equal(hits, per_pixel * flipped)
    # each pixel fires while the edge crosses its centre ray: x_edge(t) = -0.6 + shift * fps * t at z = 2
    x_centre = (x + 0.5 - W / 2) / F_PX * 2.0
    t_cross = (x_centre + 0.6) / (shift * FPS)
    dt_sub = 1 / FPS / counts[0]
    assert np.all(np.abs(t - t_cross) <= dt_sub + 1e-12) and np.all(np.diff(t) >= 0)
    arrays = ev.to_arrays(x, y, t, p)
    assert arrays["events_t"].dtype == np.int64 and arrays["events_t"].max() <= 1e5  # microseconds in [0, 0.1 s]
    # the reverse motion (dark plate retreating) gives ON events, as many
    back = edge_scene(-shift)
    rb = RaycastRenderer().render(back, 0, {"instance"})
    uncovered = (rb[0]["instance"] == 2) & (rb[1]["instance"] == 1)
    x2, y2, t2, p2 = stream(back, e, [10])[0]
    assert uncovered.sum() == 8 * H  # the edge starts 8 px from the left border
    assert len(t2) == per_pixel * uncovered.sum() and (p2 == 1).all()


def test_static_scene_without_noise_gives_no_events():
    scene = edge_scene(0.0, frames=3)
    for sub in ([4, 4], [1, 7]):
        out = stream(scene, EventSpec(leak_rate_hz=0.0, shot_noise_rate_hz=0.0), sub)
        assert len(out) == 3 and all(len(o[2]) == 0 for o in out)


def test_refractory_period_is_respected():
    # one pixel row whose log intensity rises 2000 /s: a 0.2 crossing every 0.1 ms; sub-frames every 1 ms
    rate, C, R = 2000.0, 0.2, 0.00035
    e = EventSpec(pos_thres=C, sigma_thres=0.0, refractory_period_s=R, leak_rate_hz=0.0, shot_noise_rate_hz=0.0)
    sim = ev.EventSimulator(e, np.zeros((1, 3)), 0.0, np.random.default_rng(0))
    ts = []
    for k in range(1, 11):
        x, y, t, p = sim.step(np.full((1, 3), rate * k * 1e-3), k * 1e-3)
        ts.append(t[x == 0])
    t = np.concatenate(ts)
    expected, last = [], -np.inf  # independent: walk the crossing times, keep those >= R after the last kept
    for j in range(1, 101):
        tc = j * C / rate
        if tc - last >= R - 1e-12:
            expected.append(tc)
            last = tc
    assert np.allclose(t, expected) and len(t) == 25
    assert np.diff(t).min() >= R - 1e-12
    free = ev.EventSimulator(
        e.model_copy(update={"refractory_period_s": 0.0}), np.zeros((1, 1)), 0.0, np.random.default_rng(0)
    )
    assert len(free.step(np.full((1, 1), 2.0), 1e-3)[2]) == 10  # without it: every crossing


def test_leak_and_shot_noise_rates():
    shape, T, steps = (20, 50), 2.1, 210
    e = EventSpec(sigma_thres=0.0, refractory_period_s=0.0, leak_rate_hz=5.0, shot_noise_rate_hz=0.0)
    sim = ev.EventSimulator(e, np.zeros(shape), 0.0, np.random.default_rng(1))
    leak = [sim.step(np.zeros(shape), (k + 1) * T / steps) for k in range(steps)]
    n_leak = sum(len(o[2]) for o in leak)
    assert n_leak == 10 * shape[0] * shape[1]  # floor(5 Hz x 2.1 s) ON events per static pixel
    assert all((o[3] == 1).all() for o in leak)
    e = EventSpec(sigma_thres=0.0, refractory_period_s=0.0, leak_rate_hz=0.0, shot_noise_rate_hz=3.0)
    sim = ev.EventSimulator(e, np.zeros(shape), 0.0, np.random.default_rng(2))
    shot = [sim.step(np.zeros(shape), (k + 1) * T / steps) for k in range(steps)]
    n = sum(len(o[2]) for o in shot)
    mean = 3.0 * T * shape[0] * shape[1]
    assert abs(n - mean) < 5 * math.sqrt(mean)
    pol = np.concatenate([o[3] for o in shot])
    assert abs((pol == 1).mean() - 0.5) < 0.05


def test_threshold_mismatch_is_per_pixel_and_reproducible():
    e = EventSpec(sigma_thres=0.03)
    a = ev.EventSimulator(e, np.zeros((50, 50)), 0.0, np.random.default_rng(5))
    b = ev.EventSimulator(e, np.zeros((50, 50)), 0.0, np.random.default_rng(5))
    assert np.array_equal(a.cp, b.cp) and abs(a.cp.std() - 0.03) < 0.005 and abs(a.cn.mean() - 0.2) < 0.005


def test_event_frame_and_voxel_grid_agree_with_the_events():
    rng = np.random.default_rng(0)
    n = 500
    x, y = rng.integers(0, 8, n), rng.integers(0, 6, n)
    t, p = np.sort(rng.uniform(0.1, 0.2, n)), rng.choice([-1, 1], n).astype(np.int8)
    frame = ev.event_frame(x, y, p, 8, 6)
    assert frame.shape == (6, 8, 2) and frame.sum() == n
    assert frame[..., 0].sum() == (p == 1).sum()
    for bins in (1, 5):
        vox = ev.voxel_grid(x, y, t, p, 0.1, 0.2, bins, 8, 6)
        assert vox.shape == (6, 8, bins)
        assert np.allclose(vox.sum(-1), frame[..., 0].astype(float) - frame[..., 1], atol=1e-5)  # weights sum to 1
    one = ev.voxel_grid([2], [3], [0.125], [1], 0.1, 0.2, 5, 8, 6)  # t* = 4 * 0.25 = 1.0: all in bin 1
    assert one[3, 2, 1] == 1.0 and one.sum() == 1.0


@pytest.mark.parametrize("s", [[0.25, 0.5], [1.0]])
def test_interval_scene_is_exact_at_the_frames_and_linear_for_rigid_motion(s):
    scene = edge_scene(0.5, frames=3)
    sub = timing.interval_scene(scene, 0, 1, np.array(s))
    dark = sub.objects[1].poses
    assert np.allclose(dark[:, 0, 3], 0.5 * (1 + np.array(s)))  # translation: linear between frames 1 and 2
    if s == [1.0]:
        assert np.array_equal(dark[0], scene.objects[1].poses[2])
