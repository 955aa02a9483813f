"""The kappa policy on synthetic covariances and the first nudge (eq. 3.1)."""

import numpy as np
import pytest

from nudgeseg.policy import choose_cluster, covariance_kappa, first_nudge, flow_kappa, kappa_nudge


def test_covariance_kappa_and_eigenvectors():
    kappa, vmin, vmax = covariance_kappa(np.diag([9.0, 1.0]))
    assert kappa == pytest.approx(9.0)
    assert abs(vmin @ [0, 1]) == pytest.approx(1.0) and abs(vmax @ [1, 0]) == pytest.approx(1.0)
    R = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    kappa, vmin, _ = covariance_kappa(R @ np.diag([4.0, 0.5]) @ R.T)
    assert kappa == pytest.approx(8.0)
    assert abs(vmin @ R[:, 1]) == pytest.approx(1.0)


def test_flow_kappa_matches_eq_3_5():
    rng = np.random.default_rng(1)
    v = rng.normal(0, 1, (5000, 2)) * [3.0, 1.0]
    kappa, _, _ = flow_kappa(v)
    assert kappa == pytest.approx(9.0, rel=0.1)


def test_second_largest_kappa_unless_below_tau():
    assert choose_cluster([5.0, 20.0, 3.0], tau=2.0) == 0  # second largest (5 > tau)
    assert choose_cluster([1.5, 20.0, 1.2], tau=2.0) == 1  # kappa_* = 1.5 <= tau: the largest
    assert choose_cluster([7.0], tau=2.0) == 0
    assert choose_cluster([], tau=2.0) is None


def test_kappa_nudge_pushes_along_v_min_away_from_the_centre():
    flow = np.zeros((40, 60, 2))
    a = np.zeros((40, 60), bool)
    a[5:15, 40:55] = True
    b = np.zeros((40, 60), bool)
    b[25:35, 5:20] = True
    rng = np.random.default_rng(2)
    flow[a] = [2.0, 0.0] + rng.normal(0, 1, (a.sum(), 2)) * [1.0, 0.2]  # kappa ~ 25, v_min ~ y
    flow[b] = [0.0, 2.0] + rng.normal(0, 1, (b.sum(), 2)) * [0.5, 0.3]  # kappa ~ 2.8, v_min ~ y
    n = kappa_nudge([a, b], flow, centre=(30, 20), length=8, tau=2.0)
    assert n.target == 1  # second-largest kappa, above tau
    assert abs(n.direction[1]) > 0.9 and n.direction[1] > 0  # v_min of b is y; b lies below the centre
    n = kappa_nudge([a, b], flow, centre=(30, 20), length=8, tau=5.0)
    assert n.target == 0 and abs(n.direction[1]) > 0.9 and n.direction[1] < 0  # a lies above the centre


def test_first_nudge_farthest_and_closest():
    rho = np.zeros((60, 80))
    rho[20:40, 10:50] = 1.0  # an elongated blob
    rho[45:50, 70:75] = 0.4  # below threshold
    far = first_nudge(rho, 10.0, "farthest")
    near = first_nudge(rho, 10.0, "closest")
    centre = np.array([30.0, 30.0])
    assert np.linalg.norm(np.array(far.point) - centre) > np.linalg.norm(np.array(near.point) - centre)
    assert np.linalg.norm(np.array(far.point) - centre) == pytest.approx(np.hypot(20, 10), abs=1.0)
    d = centre - np.array(far.point)
    assert np.dot(d / np.linalg.norm(d), far.direction) == pytest.approx(1.0, abs=1e-3)  # blob centroid vs (30, 30)
    assert first_nudge(np.zeros((10, 10)), 5.0) is None
    with pytest.raises(ValueError, match="first_point"):
        first_nudge(rho, 5.0, "middle")
