"""Policies on synthetic perception outputs: PID, navigation (depth, uncertainty), gap, attention, dodge."""

import math

import numpy as np
import pytest

from mavdeploy.policies import (
    PID,
    NavigationController,
    depth_gamma,
    dodge_direction,
    dodge_sticks,
    image_velocity,
    navigate_depth,
    navigate_uncertainty,
    nearest_direction,
    obstacle_mask,
    safe_mask,
    safe_point,
    split_gap,
)


# ---- PID (eq. 2.24 / 5.11) -------------------------------------------------------------------
def test_pid_terms():
    pid = PID(kp=2.0, ki=0.5, kd=0.1)
    assert pid.update(1.0, 0.1) == pytest.approx(2.0 + 0.5 * 0.1)  # no derivative kick on the first call
    assert pid.update(1.5, 0.1) == pytest.approx(3.0 + 0.5 * 0.25 + 0.1 * 5.0)


def test_pid_anti_windup():
    free = PID(kp=1.0, ki=1.0)
    clamped = PID(kp=1.0, ki=1.0, output_limit=1.0)
    for _ in range(100):  # a long saturated push
        free.update(2.0, 0.1)
        assert clamped.update(2.0, 0.1) == 1.0
    assert free.integral == pytest.approx(20.0) and clamped.integral < 0.2
    # the error reverses: the clamped loop answers at once, the wound-up one would not
    assert clamped.update(-0.5, 0.1) < 0 < free.update(-0.5, 0.1)
    limited = PID(kp=0.0, ki=2.0, integral_limit=0.5)
    for _ in range(100):
        u = limited.update(1.0, 0.1)
    assert u == pytest.approx(0.5)


def test_pid_derivative_filter_and_vectors():
    raw, filt = PID(0, 0, 1.0), PID(0, 0, 1.0, derivative_tau=0.2)
    raw.update(0.0, 0.01), filt.update(0.0, 0.01)
    assert raw.update(1.0, 0.01) == pytest.approx(100.0)  # a step: unfiltered spike
    assert filt.update(1.0, 0.01) == pytest.approx(100.0 * 0.01 / 0.21)
    vec = PID(1.0, output_limit=1.0)
    np.testing.assert_allclose(vec.update([0.5, -3.0], 0.1), [0.5, -1.0])
    with pytest.raises(ValueError, match="dt must be > 0"):
        vec.update(1.0, 0.0)


# ---- navigation from depth (eq. 5.9-5.10) ------------------------------------------------------
def _corridor(h=48, w=64, wall=1.0, far=6.0, gap=(40, 60)):
    d = np.full((h, w), wall)
    d[:, gap[0] : gap[1]] = far
    return d


def test_depth_navigation_heads_for_the_largest_safe_blob():
    d = _corridor()
    d[30:, :] = 0.3  # the floor in the bottom half: closer than anything, and ignored
    mask = safe_mask(d, z_safe=2.0)
    assert not mask[24:].any() and mask[:24, 40:60].all() and not mask[:24, :40].any()
    nav = navigate_depth(d, goal=(32.0, 24.0), z_safe=2.0)
    np.testing.assert_allclose(nav.local, [50.0, 12.0])  # centre of the free columns, top half
    assert nav.closest == 1.0 and nav.weight == pytest.approx(1 / (1 + math.exp(-1.0)))
    np.testing.assert_allclose(nav.point, nav.weight * nav.local + (1 - nav.weight) * np.array([32.0, 24.0]))


def test_gamma_weighs_the_local_direction_more_when_close():
    assert depth_gamma(0.2) > depth_gamma(1.0) > depth_gamma(10.0) > 0.5
    assert depth_gamma(1e9) == pytest.approx(0.5)


def test_depth_navigation_with_no_safe_pixel_goes_for_the_farthest():
    d = np.full((20, 20), 0.5)
    d[3, 15] = 0.9
    assert navigate_depth(d, goal=(10, 10), z_safe=1.0).local.tolist() == [15.5, 3.5]


# ---- navigation from uncertainty (eq. 2.22-2.25) -----------------------------------------------
def test_uncertainty_navigation_avoids_high_uncertainty():
    u = np.full((60, 80), 0.1)
    u[:, :32] = 2.0  # a close obstacle left of the goal (high uncertainty = close)
    nav = navigate_uncertainty(u, goal=(40.0, 30.0), radius=20.0, delta=0.1)
    hood_free_x = [
        x + 0.5 for y in range(60) for x in range(32, 80) if (x + 0.5 - 40) ** 2 + (y + 0.5 - 30) ** 2 <= 400
    ]
    assert nav.local[0] == pytest.approx(np.mean(hood_free_x))  # centre of the free part of N
    assert nav.point[0] > 40  # the goal point is pulled right, away from the obstacle
    z_close = 1 / 2.0
    assert nav.closest == pytest.approx(z_close)
    z_o = 1 / 0.1  # the second most unsafe region: the free sectors
    assert nav.weight == pytest.approx(1 / (1 + math.exp(-z_o / z_close)))
    both = np.stack([u, u])  # the two flow channels: the same decision from their norm
    assert navigate_uncertainty(both, (40.0, 30.0), 20.0).local == pytest.approx(nav.local)


def test_navigation_controller_turns_towards_the_point():
    ctl = NavigationController(PID(1.0), PID(1.0), vehicle="copter", lateral="yaw", forward=0.4)
    s = ctl.update(np.array([60.0, 12.0]), (48, 64), dt=0.1)  # right of and above the centre
    assert s[3] > 0 and s[2] > 0 and s[1] == 0.4 and s[0] == 0
    car = NavigationController(PID(1.0), vehicle="car", forward=0.3)
    s = car.update(np.array([10.0, 24.0]), (48, 64), dt=0.1)
    assert s[3] < 0 and s[2] == 0.3
    with pytest.raises(ValueError, match="a car can only yaw"):
        NavigationController(PID(1.0), vehicle="car", lateral="roll")


# ---- gap (eq. 5.12) ----------------------------------------------------------------------------
def test_gap_safe_point_is_the_median_of_the_larger_mask():
    d = np.full((60, 80), 1.5)  # a wall
    d[10:30, 50:70] = 5.0  # a big gap, top right
    d[45:50, 5:10] = 5.0  # a small one: not the largest
    f, b = split_gap(d)
    assert b.sum() == 400 and b[10:30, 50:70].all() and not b[45:50, 5:10].any()
    assert f.sum() == 60 * 80 - 400
    x, y = safe_point(f, b)  # |F| >= |B|: the foreground's median
    ys, xs = np.nonzero(f)
    assert (x, y) == (np.median(xs) + 0.5, np.median(ys) + 0.5)
    d2 = np.full((60, 80), 5.0)  # mostly gap, a thin frame of wall
    d2[:5], d2[-5:], d2[:, :5], d2[:, -5:] = 1.5, 1.5, 1.5, 1.5
    f2, b2 = split_gap(d2)
    assert b2.sum() > f2.sum()
    assert tuple(safe_point(f2, b2)) == (40.0, 30.0)  # the gap's median: the image centre


# ---- four-direction attention (eq. 5.13) -------------------------------------------------------
def test_attention_picks_the_direction_of_the_nearest_reading():
    r = {d: np.full((8, 8), 3.0) for d in "fblr"}
    r["l"][2, 5] = 0.4
    r["b"][0, 0] = 0.0  # an invalid zone is not a near obstacle
    direction, l_min = nearest_direction(r)
    assert direction == "l" and l_min.tolist() == [3.0, 3.0, 0.4, 3.0]
    arr = np.stack([r[d] for d in "fblr"])
    arr[3, 7, 7] = 0.4  # a tie: the first in f, b, l, r order
    assert nearest_direction(arr)[0] == "l"
    with pytest.raises(ValueError, match=r"readings for \['r'\] missing"):
        nearest_direction({d: r[d] for d in "fbl"})


# ---- dodge -------------------------------------------------------------------------------------
def test_dodge_moves_perpendicular_to_the_obstacle_path_away_from_it():
    shape = (48, 64)
    frames = []
    for cx in (10, 16, 22):  # an obstacle crossing left to right, above the centre
        u = np.random.default_rng(cx).uniform(0, 0.2, shape)
        u[8:16, cx - 4 : cx + 4] = 3.0
        u[40, 60] = 3.0  # a speck the opening removes
        frames.append(u)
    masks = [obstacle_mask(u) for u in frames]
    assert masks[0].sum() == 64 and not masks[0][40, 60]
    cents = [np.array([np.nonzero(m)[1].mean() + 0.5, np.nonzero(m)[0].mean() + 0.5]) for m in masks]
    np.testing.assert_allclose(image_velocity(cents), [6.0, 0.0])
    d = dodge_direction(cents, shape)
    np.testing.assert_allclose(d, [0.0, 1.0])  # path above the centre: move down, away from it
    np.testing.assert_allclose(dodge_sticks(d), [0.0, 0.0, -1.0, 0.0])  # down = less throttle
    below = [c + np.array([0, 30.0]) for c in cents]  # the same path below the centre: move up
    np.testing.assert_allclose(dodge_direction(below, shape), [0.0, -1.0])
    with pytest.raises(ValueError, match="does not move"):
        dodge_direction([cents[0], cents[0]], shape)
