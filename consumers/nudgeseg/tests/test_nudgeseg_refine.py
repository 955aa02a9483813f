"""Algorithm 1 and mask propagation on hand-made masks."""

import numpy as np

from nudgeseg.refine import iou, mean_iou, propagate, refine


def box(y0, y1, x0, x1, shape=(40, 60)):
    m = np.zeros(shape, bool)
    m[y0:y1, x0:x1] = True
    return m


def test_overlapping_cluster_updates_the_mask_as_a_union():
    h = box(10, 20, 10, 20)
    c = box(12, 22, 10, 20)  # the same object, seen a little lower
    out = refine([h], [c])
    assert len(out) == 1 and (out[0] == (h | c)).all()


def test_disjoint_cluster_creates_a_new_hypothesis():
    out = refine([box(10, 20, 10, 20)], [box(25, 35, 40, 50)])
    assert len(out) == 2 and (out[1] == box(25, 35, 40, 50)).all()


def _flow(*moves, shape=(40, 60)):
    f = np.zeros((*shape, 2))
    for mask, v in moves:
        f[mask] = v
    return f


def test_a_hypothesis_of_two_objects_splits_when_one_moves():
    a, b = box(10, 20, 10, 20), box(10, 20, 20, 30)
    flow = _flow((a, (3.0, 0.0)))  # the nudge moved a only
    out = refine([a | b], [a], flow=flow)
    assert len(out) == 2
    assert any((m == a).all() for m in out) and any((m == b).all() for m in out)
    # without the motion evidence the same masks merge (the rest could be an unclustered part)
    assert len(refine([a | b], [a])) == 1


def test_the_rest_that_moves_with_the_cluster_or_is_hidden_stays_the_same_object():
    a, b = box(10, 20, 10, 20), box(10, 20, 20, 30)
    # b turns with a (left out of the cluster, e.g. noise points): one rigid motion, so one object
    ys, xs = np.mgrid[0:40, 0:60]
    turn = np.stack([-(ys - 15) * 0.1 + 3.0, (xs - 20) * 0.1], -1)
    assert len(refine([a | b], [a], flow=turn)) == 1
    # b's flow is unknown (hidden in the new frame): no evidence that it stayed, so no split
    assert len(refine([a | b], [a], flow=_flow((a, (3.0, 0.0))), valid=~b)) == 1
    # a still rim one pixel wide along a is the mask's error: dropped, not a hypothesis of its own
    rim = box(10, 20, 20, 21)
    out = refine([a | rim], [a], flow=_flow((a, (3.0, 0.0))), min_area=5)
    assert len(out) == 1 and (out[0] == a).all()


def test_pieces_of_one_object_merge_and_conflicts_go_to_the_latest_motion():
    left, right = box(10, 20, 10, 15), box(10, 20, 15, 20)
    other = box(10, 20, 30, 40)
    c = box(10, 20, 10, 20) | box(10, 20, 30, 32)  # one rigid motion over both pieces, grazing `other`
    out = refine([left, right, other], [c], flow=_flow((c, (2.0, 1.0))))
    assert len(out) == 2
    assert any((m == c).all() for m in out)
    assert any((m == (other & ~c)).all() for m in out)
    assert not np.logical_and(out[0], out[1]).any()


def test_small_masks_dropped_and_matching_iou():
    assert refine([box(0, 2, 0, 2)], [], min_area=12) == []
    a, b = box(0, 10, 0, 10), box(0, 10, 20, 30)
    assert mean_iou([a, b], [b, a]) == 1.0
    assert mean_iou([a], [a, b]) == 0.5
    assert iou(a, box(0, 10, 5, 15)) == 50 / 150


def test_propagate_moves_a_mask_by_its_flow():
    m = box(10, 20, 10, 20)
    flow = np.zeros((40, 60, 2))
    flow[m] = (5.0, -3.0)
    assert (propagate(m, flow) == box(7, 17, 15, 25)).all()
    # pixels without a correspondence (hidden in the new frame) are dropped, not left behind
    hidden = box(10, 20, 10, 12)
    assert (propagate(m, flow, close=1, valid=~hidden) == box(7, 17, 17, 25)).all()
