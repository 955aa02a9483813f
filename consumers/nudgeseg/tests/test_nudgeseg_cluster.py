"""DBSCAN with the thesis's criteria on hand-made flow fields."""

import numpy as np

from nudgeseg.cluster import ClusterParams, angle_distance, cluster_flow, merge_rigid


def _field(h=40, w=60):
    return np.zeros((h, w, 2))


def test_two_rigid_motions_give_two_clusters():
    flow = _field()
    flow[5:20, 5:25] = (3.0, 0.0)  # object A slides right
    flow[22:36, 30:55] = (0.0, -3.0)  # object B slides up
    masks = cluster_flow(flow, ClusterParams())
    assert len(masks) == 2
    a = np.zeros(flow.shape[:2], bool)
    a[5:20, 5:25] = True
    b = np.zeros(flow.shape[:2], bool)
    b[22:36, 30:55] = True
    assert {int(m.sum()) for m in masks} == {int(a.sum()), int(b.sum())}
    assert any((m == a).all() for m in masks) and any((m == b).all() for m in masks)


def test_touching_objects_split_by_magnitude_and_by_angle():
    flow = _field()
    flow[10:30, 10:30] = (2.0, 0.0)
    flow[10:30, 30:50] = (4.5, 0.0)  # same direction, magnitude differs by 2.5 > tau_m
    assert len(cluster_flow(flow, ClusterParams(tau_m=1.0))) == 2
    assert len(cluster_flow(flow, ClusterParams(tau_m=3.0))) == 1
    flow[10:30, 30:50] = (0.0, 2.0)  # same magnitude, 90 degrees apart
    assert len(cluster_flow(flow, ClusterParams(tau_a=np.radians(25)))) == 2
    assert len(cluster_flow(flow, ClusterParams(tau_a=np.radians(95)))) == 1


def test_angle_distance_wraps_around_two_pi():
    assert np.isclose(angle_distance(np.radians(355.0), np.radians(5.0)), np.radians(10.0))
    assert np.isclose(angle_distance(-np.pi + 0.01, np.pi - 0.01), 0.02)
    # a rigid motion whose direction straddles the +-pi cut (leftwards, tilted up and down) stays one cluster
    flow = _field()
    ang = np.where(np.arange(40)[:, None] < 20, np.pi - 0.05, -np.pi + 0.05) * np.ones((40, 60))
    flow[..., 0], flow[..., 1] = 3 * np.cos(ang), 3 * np.sin(ang)
    masks = cluster_flow(flow, ClusterParams(tau_a=np.radians(10)))
    assert len(masks) == 1 and masks[0].all()


def test_still_pixels_and_sparse_noise_are_dropped():
    rng = np.random.default_rng(0)
    flow = _field()
    flow[5:25, 5:25] = (3.0, 1.0)
    ys, xs = rng.integers(0, 40, 15), rng.integers(30, 60, 15)  # isolated fast pixels: DBSCAN noise
    flow[ys, xs] = rng.normal(0, 5, (15, 2))
    masks = cluster_flow(flow, ClusterParams())
    assert len(masks) == 1 and masks[0][5:25, 5:25].all() and masks[0].sum() == 400


def test_pieces_of_one_turning_object_merge_but_two_shifted_objects_do_not():
    ys, xs = np.mgrid[0:40, 0:60].astype(np.float64)
    turn = np.stack([-(ys - 20) * 0.2, (xs - 30) * 0.2], -1)  # an object turning about (30, 20)
    left, right = np.zeros((40, 60), bool), np.zeros((40, 60), bool)
    left[10:30, 15:30], right[10:30, 30:45] = True, True
    out = merge_rigid([left, right], turn)
    assert len(out) == 1 and (out[0] == (left | right)).all()
    shifted = np.zeros((40, 60, 2))
    shifted[left], shifted[right] = (2.0, 0.0), (4.5, 0.0)
    assert len(merge_rigid([left, right], shifted)) == 2
    assert len(merge_rigid([left, np.roll(right, 5, axis=1)], turn)) == 2  # not touching: never merged
