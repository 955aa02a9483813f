"""The application policies on synthetic score maps with known answers, and the PID of eq. 2.24."""

import math

import numpy as np
import pytest
import torch

from ajna.apply import PID, binarize, gap_mask, imo_mask, iou, navigation_command, pile_mask, safe_point, track


def disk(h, w, cu, cv, r):
    v, u = np.mgrid[0:h, 0:w]
    return (u + 0.5 - cu) ** 2 + (v + 0.5 - cv) ** 2 <= r * r


def noisy(mask, seed=0, hi=5.0, lo=0.2):
    rng = np.random.default_rng(seed)
    return np.where(mask, hi, lo) * rng.uniform(0.7, 1.3, mask.shape)


def test_imo_detection_and_tracking():
    h, w = 120, 160
    masks = []
    for k, cu in enumerate((40.0, 55.0, 70.0)):  # an obstacle moving right
        truth = disk(h, w, cu, 50.0, 12)
        score = noisy(truth, k)
        score[5, 5] = 50.0  # an isolated speck: removed by the opening
        det = imo_mask(score)
        assert iou(det, truth) > 0.9
        masks.append(det)
    t = track(masks)
    assert t.predicted[0] == pytest.approx(85.0, abs=1.0) and t.predicted[1] == pytest.approx(50.0, abs=1.0)
    # safe direction: away from the predicted image position (it is left of and above the centre -> go right/down)
    assert t.safe_direction[0] < 0 or t.safe_direction[1] > 0
    assert math.hypot(*t.safe_direction) == pytest.approx(1.0)
    assert track([masks[0], np.zeros_like(masks[0]), masks[2]]) is None


def test_navigation_picks_the_free_region_and_weights():
    h, w = 120, 160
    rng = np.random.default_rng(1)
    score = np.full((h, w), 5.0)  # an obstacle close on the left half of N ...
    score[:, 80:] = 1.0  # ... something farther on the right ...
    score[:, 100:120] = 0.2  # ... and a free band in it
    cmd = navigation_command(score * rng.uniform(0.9, 1.1, score.shape), (80.0, 60.0))
    assert 90.0 < cmd.v_free[0] < 120.0 and cmd.v_free[1] == pytest.approx(60.0, abs=2.0)
    assert cmd.z_close == pytest.approx(1 / 5.5, rel=0.05)
    assert cmd.z_o == pytest.approx(1 / 1.1, rel=0.05)  # the second most unsafe region: the right half
    assert cmd.w == pytest.approx(1 / (1 + math.exp(-cmd.z_o / cmd.z_close)))
    assert cmd.direction[0] == pytest.approx((1 - cmd.w) * 80.0 + cmd.w * cmd.v_free[0])
    pid = PID(kp=2.0, ki=1.0, kd=0.5)
    assert np.allclose(pid.step([1.0, 0.0], 0.1), [2.0 + 0.1, 0.0])
    assert np.allclose(pid.step([0.5, 0.0], 0.1), [1.0 + 0.15 + 0.5 * (-5.0), 0.0])


def test_gap_mask_and_safe_point():
    h, w = 120, 160
    truth = disk(h, w, 90.0, 60.0, 25)
    ring = truth & ~disk(h, w, 90.0, 60.0, 19)  # uncertainty only at the rim (occlusions of the gap's edge)
    scores = [noisy(ring, s) for s in range(3)]
    g = gap_mask(scores)
    assert iou(g, truth) > 0.8
    sp = safe_point(g)
    assert sp == pytest.approx((90.0, 60.0), abs=1.5)
    assert safe_point(np.zeros((4, 4), bool)) is None


def test_pile_mask_and_binarize():
    h, w = 96, 128
    truth = disk(h, w, 64.0, 60.0, 20)
    edge = truth & ~disk(h, w, 64.0, 60.0, 15)
    assert iou(pile_mask(noisy(edge, 2)), truth) > 0.8
    assert not binarize(np.ones((5, 5))).any()


def test_pile_mask_fills_each_object_from_the_slivers_of_two_motions():
    """A camera moving right, then left, of view f uncovers a crescent on each side of every object; the two
    crescents' hull is the object. What touches the image's edge (leaving the view) is dropped."""
    h, w = 120, 160
    objects = [(50.0, 60.0, 14), (115.0, 70.0, 12)]
    truth = np.zeros((h, w), bool)
    fw, bw = np.zeros((h, w), bool), np.zeros((h, w), bool)
    for cu, cv, r in objects:
        body = disk(h, w, cu, cv, r)
        truth |= body
        fw |= disk(h, w, cu - 2, cv, r) & ~body  # uncovered on the left
        bw |= disk(h, w, cu + 2, cv, r) & ~body  # and on the right
    fw[:, :3] = True  # the strip the motion takes out of view
    one = pile_mask(noisy(fw, 3))
    both = pile_mask(np.maximum(noisy(fw, 3), noisy(bw, 4)))
    assert not both[:, :3].any()
    assert iou(both, truth) > 0.8 > iou(one, truth) + 0.1
    from scipy import ndimage

    assert (
        ndimage.label(both)[1] == 2 and not both[60, 82]
    )  # two objects stay two blobs: the table between them is not filled


def test_pile_ground_truth_row_segments_a_rendered_pile(render_pile, tmp_path):
    from ajna.apply import run_task

    root = render_pile(tmp_path / "pile", ["camera.resolution=[160,120]", "dataset.scenes=1", "dataset.frames=4"])

    def no_network(x):  # the ground-truth row does not read it; a constant map segments nothing
        z = torch.zeros(x.shape[0], 2, x.shape[-2], x.shape[-1])
        return z, z, z + 1.0

    table = run_task("pile", root, no_network, baselines=True)
    rows = table["methods"]
    assert rows["ground_truth"]["trials"] == 2  # frames 1 and 2 have both neighbours
    assert rows["ground_truth"]["value"] > 0.4
    assert rows["ajna"]["value"] == 0.0
