"""How the applications are scored: each test here fails on one of the scoring bugs the first version had
(IMO opening, window-level DR, static-world residual, gap IoU against one hole, N on the image centre,
the safe point's grow rule), on those of the second (gap: consecutive pairs, Otsu in log space) and on the
loader's task keys."""

from __future__ import annotations

import glob
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ajna.apply import (
    binarize,
    dodge_trial,
    filled,
    gap_detected,
    gap_mask,
    goal_pixel,
    ground_truth_score,
    imo_mask,
    iou,
    largest_component,
    navigation_command,
    safe_point,
    silhouette_iou,
    window_bounds,
)
from ajna.baselines import ego_residual
from ajna.data import linear_to_srgb
from worldgen.cli.main import main
from worldgen.data import DEFAULT_METADATA, TASK_METADATA, WorldGenDataset
from worldgen.format import FormatError
from worldgen.tasks import masks as task_masks

from .test_ajna_apply import disk, noisy

SPECS = Path(__file__).resolve().parents[3] / "scenespecs"


def test_imo_mask_keeps_a_small_thrown_object():
    # a 5-pixel-radius object at 160x120 (what a throw looks like for most of its flight)
    truth = disk(120, 160, 70.0, 40.0, 3.2)
    assert 25 <= truth.sum() <= 40
    assert iou(imo_mask(noisy(truth, 3)), truth) >= 0.8


def test_dodge_trial_is_per_throw_and_needs_three_tracked_pairs():
    nan = float("nan")
    # before launch (static, invisible to motion) the pairs are not in flight: they cannot fail the trial
    assert dodge_trial([False] * 5 + [True] * 4, [0.0] * 5 + [0.9, 0.8, 0.7, 0.2]) is True
    assert dodge_trial([True] * 4, [0.9, 0.2, 0.9, 0.9]) is False  # no three consecutive detections
    assert dodge_trial([True, True, False, True, True], [0.9] * 5) is None  # never three in flight: no trial
    assert dodge_trial([False, True, True, True], [nan, 0.5, 0.6, 0.5]) is True


def _plane_sample(move_object: bool):
    """A camera translating and turning over a fronto-parallel plane (5 m) with one 'object' patch (id 7)."""
    h, w = 24, 32
    K = torch.tensor([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]], dtype=torch.float64)
    c2w0 = torch.eye(4, dtype=torch.float64)
    a = 0.05
    c2w1 = torch.tensor(
        [[np.cos(a), 0, np.sin(a), 0.3], [0, 1, 0, 0.1], [-np.sin(a), 0, np.cos(a), 0.2], [0, 0, 0, 1]],
        dtype=torch.float64,
    )
    inst = torch.ones(1, h, w, dtype=torch.int64)
    inst[0, 8:16, 10:20] = 7
    p0 = torch.eye(4, dtype=torch.float64)[None].repeat(2, 1, 1)
    p1 = p0.clone()
    if move_object:
        p1[1, :3, 3] = torch.tensor([0.4, -0.2, 0.0])
    common = {
        "depth": torch.full((1, h, w), 5.0),
        "instance": inst,
        "K": K,
        "object_ids": torch.tensor([1, 7]),
        "object_classes": torch.tensor([1, 2]),
    }
    f0 = dict(common, camera_to_world=c2w0, world_to_camera=torch.linalg.inv(c2w0), object_poses=p0)
    f1 = dict(common, camera_to_world=c2w1, world_to_camera=torch.linalg.inv(c2w1), object_poses=p1)
    return {"frame0": f0, "frame1": f1}, inst[0].numpy() == 7


def test_dodge_ground_truth_is_the_independent_motion_only():
    still, _ = _plane_sample(False)
    s = ground_truth_score("dodge", still)
    assert np.allclose(s, 1e-3, atol=1e-4)  # ego-motion (translation + rotation) cancels exactly
    moving, obj = _plane_sample(True)
    s = ground_truth_score("dodge", moving)
    assert np.allclose(s[~obj], 1e-3, atol=1e-4) and s[obj].min() > 1.0
    assert iou(imo_mask(s), obj) == 1.0


def test_gap_detection_counts_any_hole_and_safe_point_follows_the_format():
    h, w = 120, 160
    small, big = disk(h, w, 40.0, 60.0, 14), disk(h, w, 115.0, 60.0, 16)
    assert gap_detected(small, small | big)  # the policy picked the other (passable) hole
    assert not gap_detected(small | big, small | big) or iou(small | big, big) >= 0.5
    assert not gap_detected(disk(h, w, 80.0, 20.0, 10), small | big)
    rng = np.random.default_rng(0)
    task = SimpleNamespace(kind="gap", wall_id=2)
    for _ in range(40):  # the exact rule of worldgen/tasks/masks.py
        gap = disk(h, w, *rng.uniform([20, 20], [140, 100]), rng.uniform(3, 25))
        inst = np.where(gap, 3, 2)
        inst[rng.random((h, w)) < 0.2] = 1  # floor pixels in the band are not wall
        ref = task_masks.safe_point(task, None, None, 0, {"gap_mask": gap}, inst)
        assert safe_point(largest_component(gap), inst == 2) == pytest.approx(tuple(ref))


def test_navigation_window_is_the_formats_and_follows_the_goal():
    assert window_bounds((120, 160), (20.4, 100.6), 0.25) == (60, 120, 0, 61)
    free = np.zeros((120, 160), bool)
    free[10:40, 110:150] = True  # free only to the upper right
    free[70:110, 10:40] = True  # and lower left
    score = np.where(free, 0.01, 1.0)
    cmd = navigation_command(score, (130.0, 25.0), 0.25)
    assert cmd.v_free == pytest.approx((130.0, 25.0))  # N around the goal, not the image centre
    cmd = navigation_command(score, (25.0, 90.0), 0.25)
    assert cmd.v_free == pytest.approx((25.0, 90.0))


@pytest.fixture(scope="module")
def forest(tmp_path_factory):
    out = tmp_path_factory.mktemp("ajna-forest") / "forest"
    assert (
        main(
            [
                "render",
                str(SPECS / "forest.toml"),
                "--out",
                str(out),
                "--quiet",
                "--workers",
                "1",
                "--set",
                "dataset.scenes=1",
                "--set",
                "dataset.frames=2",
                "--set",
                "camera.resolution=[64,48]",
            ]
        )
        == 0
    )
    return out


def test_loader_task_keys_and_the_datasets_safe_point(forest):
    ds = WorldGenDataset(forest, ["free_mask", "safe_point"], metadata=DEFAULT_METADATA + ("goal", "obstacle_ids"))
    f = ds[0]
    z = np.load(sorted(glob.glob(str(forest / "shards" / "*" / "*.npz")))[0])
    assert np.array_equal(f["goal"].numpy(), z["goal"]) and np.array_equal(f["obstacle_ids"].numpy(), z["obstacle_ids"])
    assert "goal" in TASK_METADATA and "task" not in TASK_METADATA
    # the policy on a perfect free/occupied score reproduces the dataset's safe point exactly
    ref = f["safe_point"].numpy()
    assert np.all(np.isfinite(ref))
    score = np.where(f["free_mask"][0].numpy(), 1e-3, 1.0)
    cmd = navigation_command(score, goal_pixel(f), 0.25)
    assert cmd.v_free == pytest.approx(tuple(ref))
    with pytest.raises(FormatError, match=r"000000-cam0-0000\.npz: no metadata \['throw_ids'\]"):
        WorldGenDataset(forest, ["free_mask"], metadata=DEFAULT_METADATA + ("throw_ids",))[0]
    with pytest.raises(ValueError, match="unknown metadata keys"):
        WorldGenDataset(forest, ["free_mask"], metadata=("task",))
    assert not binarize(np.ones((3, 3))).any()


def test_goal_pixel_projects_the_scenes_goal():
    frame = {
        "K": torch.tensor([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]], dtype=torch.float64),
        "world_to_camera": torch.eye(4, dtype=torch.float64),
        "goal": torch.tensor([1.0, 0.5, 5.0]),
    }
    assert goal_pixel(frame) == pytest.approx((22.0, 15.0))
    frame["goal"] = torch.tensor([1.0, 0.5, -5.0])
    assert goal_pixel(frame) is None  # behind the camera: the dataset's safe point is NaN too


def test_gap_mask_cuts_a_plateau_out_of_a_spread_near_zero():
    """A classical residual: the hole a plateau at its parallax (about 2 px), the wall's residual spread over
    orders of magnitude below it. Otsu of log(score) splits the wall's spread; Otsu of the score cuts the hole."""
    h, w = 120, 160
    rng = np.random.default_rng(0)
    hole = disk(h, w, 50.0, 60.0, 14)
    score = np.where(hole, rng.uniform(1.5, 2.5, (h, w)), 10.0 ** rng.uniform(-3.0, 0.0, (h, w)))
    assert iou(gap_mask([score]), hole) > 0.8
    log_otsu = largest_component(binarize(score))
    assert iou(log_otsu, hole) < 0.5  # what gap_mask did before


def test_ego_residual_is_the_motion_off_the_dominant_plane():
    h, w = 96, 128
    uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    H = np.array([[1.01, 0.002, 1.5], [-0.003, 0.995, -0.8], [1e-5, -2e-5, 1.0]])
    p = np.stack([uu, vv, np.ones_like(uu)], -1) @ H.T
    flow = (p[..., :2] / p[..., 2:] - np.stack([uu, vv], -1)).astype(np.float32)
    patch = disk(h, w, 40.0, 50.0, 12)
    flow[patch] += np.array([2.0, -1.0], np.float32)  # what lies off the plane (parallax, or its own motion)
    r = ego_residual(flow)
    assert float(r[~patch].max()) < 0.05
    assert np.allclose(r[patch], math.hypot(2.0, 1.0), atol=0.05)
    np.testing.assert_array_equal(r, ego_residual(flow))  # RANSAC draws from a fixed seed


def test_gap_pairs_are_the_first_frame_against_each_later_one(tmp_path):
    """The gap is scored on (frame 0, frame k) pairs, k = 1 .. n-1, against frame 0's gap_mask: a predictor that
    records its inputs sees frame 0 first in every pair and each later frame second."""
    from ajna.apply import run_task

    out = tmp_path / "gap"
    overrides = [
        "camera.resolution=[48,32]",
        "dataset.scenes=1",
        "dataset.frames=4",
        "outputs.flow_fw=true",
        "outputs.depth=true",
        "outputs.instance=true",
    ]
    assert (
        main(
            ["render", str(SPECS / "gap.toml"), "--out", str(out), "--quiet", "--workers", "1"]
            + [a for o in overrides for a in ("--set", o)]
        )
        == 0
    )
    seen = []

    def predictor(x):
        seen.append(x.clone())
        n, _, hh, ww = x.shape
        return torch.zeros(n, 2, hh, ww), torch.zeros(n, 2, hh, ww), torch.ones(n, 2, hh, ww)

    table = run_task("gap", out, predictor, baselines=False)
    assert table["methods"]["ajna"]["trials"] == 1
    pairs = WorldGenDataset(out, ["rgb"], pairs=True)
    pairs = sorted((pairs[i] for i in range(len(pairs))), key=lambda p: int(p["frame0"]["frame"]))
    rgb = [linear_to_srgb(pairs[0]["frame0"]["rgb"])] + [linear_to_srgb(p["frame1"]["rgb"]) for p in pairs]
    assert len(seen) == 3
    for k, x in enumerate(seen, start=1):
        assert torch.equal(x[0, :3], rgb[0].float()) and torch.equal(x[0, 3:], rgb[k].float())


def test_dodge_iou_compares_filled_silhouettes():
    """A quadrotor-like throw (two thin arms and two legs) and a blob detection that covers exactly its extent:
    pixel IoU under 0.5, silhouette IoU 1; a blob beside it stays a miss."""
    h, w = 120, 160
    truth = np.zeros((h, w), bool)
    truth[50:52, 40:80] = True  # the arms
    truth[52:60, 48:50] = truth[52:60, 70:72] = True  # the legs
    blob = filled(truth)
    assert iou(blob, truth) < 0.5
    assert silhouette_iou(blob, truth) == 1.0
    beside = np.roll(blob, 45, axis=1)
    assert silhouette_iou(beside, truth) == 0.0
    assert silhouette_iou(np.zeros_like(truth), truth) == 0.0
