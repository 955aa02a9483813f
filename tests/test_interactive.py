"""The interactive pile environment: seeded resets, nudges through Bullet, camera moves, exact GT."""

import numpy as np
import pytest
from conftest import require_bpy

from worldgen.interactive import SEQUENCES, PileEnv, build_pile, sequence


def _object_pixels(info, oid):
    return info["instance"] == oid


def test_reset_is_seeded_and_settled():
    env = PileEnv("rocks", count=(3, 3), resolution=(96, 72))
    a, ia = env.reset(seed=3)
    b, ib = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    env.close()
    assert a.shape == (72, 96, 3) and a.dtype == np.uint8
    assert (a == b).all() and not (a == c).all()
    assert ia["settled"] and ia["objects"] == [2, 3, 4]
    assert all(np.allclose(ia["poses"][k], ib["poses"][k]) for k in ia["objects"])


def test_nudge_moves_the_touched_object_and_flow_matches_its_pose_change():
    env = PileEnv("rocks", count=(3, 3))
    _, info = env.reset(seed=0)
    ys, xs = np.nonzero(_object_pixels(info, 4))
    before = info["poses"]
    _, _, _, _, info = env.step({"kind": "nudge", "point": (xs.mean(), ys.mean()), "direction": (1, 0), "length": 12})
    env.close()
    assert info["contact"]["id"] == 4 and info["settled"]
    moved = {k: np.linalg.norm(info["poses"][k][:3, 3] - before[k][:3, 3]) for k in info["objects"]}
    assert moved[4] > 0.01  # metres
    # the rendered flow is the reprojection of the pose change wherever it is valid
    v = info["flow_valid"]
    assert np.abs(info["flow_all"][v] - info["flow"][v]).max() < 1e-4
    mag = np.hypot(info["flow"][..., 0], info["flow"][..., 1])
    assert mag[(info["prev_instance"] == 4) & v].mean() > 3  # pixels
    # mostly along the nudge direction (+u)
    assert info["flow"][(info["prev_instance"] == 4) & v, 0].mean() > 0


def test_nudge_on_empty_table_does_nothing_and_camera_move_flows_everywhere():
    env = PileEnv("rocks", count=(3, 3), resolution=(96, 72), monochrome=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (72, 96)
    _, _, _, _, info2 = env.step({"kind": "nudge", "point": (1, 1), "direction": (-1, 0), "length": 5})
    assert info2["contact"] is None
    assert all(np.allclose(info2["poses"][k], info["poses"][k], atol=1e-6) for k in info["objects"])
    _, _, _, _, info3 = env.step({"kind": "move", "move": (0.05, 0, 0)})
    env.close()
    assert np.hypot(info3["flow"][..., 0], info3["flow"][..., 1])[info3["flow_valid"]].min() > 0.1
    assert not np.allclose(info3["camera_pose"], info2["camera_pose"])


def test_sequences_follow_table_3_1_and_glue_counts_once():
    assert {k: s.count for k, s in SEQUENCES.items()} == {
        "grassmoss": (5, 8),
        "rocks": (5, 7),
        "ycb": (5, 9),
        "ycb_attached": (4, 8),
    }
    rng = np.random.default_rng(0)
    piles = [build_pile(sequence("ycb_attached"), rng) for _ in range(6)]
    assert all(4 <= len(p) <= 8 for p in piles)
    glued = [o for p in piles for o in p if o.parts == 2]
    assert glued and all(o.mesh.body_count >= 1 for o in glued)
    assert all(o.parts == 1 for o in build_pile(sequence("rocks"), rng))


def test_bad_actions_and_names_are_refused():
    with pytest.raises(ValueError, match="sequence"):
        PileEnv("marbles")
    env = PileEnv("rocks", count=(3, 3), resolution=(64, 48))
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({"kind": "move", "move": (0, 0, 0)})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action.kind"):
        env.step({"kind": "jump"})
    with pytest.raises(ValueError, match="direction"):
        env.step({"kind": "nudge", "point": (10, 10), "direction": (0, 0), "length": 5})
    env.close()


@pytest.mark.slow  # ~20 s on a loaded 2-core machine: Blender starts and renders twice
def test_cycles_renders_the_frames_and_the_ground_truth_stays_exact():
    require_bpy()
    ray = PileEnv("rocks", count=(3, 3), resolution=(32, 24))
    cyc = PileEnv("rocks", count=(3, 3), resolution=(32, 24), renderer="cycles", samples=2)
    assert cyc.config()["renderer"] == "cycles" and cyc.config()["samples"] == 2
    a, ia = ray.reset(seed=0)
    b, ib = cyc.reset(seed=0)
    assert b.shape == a.shape == (24, 32, 3) and b.dtype == np.uint8
    assert (ia["instance"] == ib["instance"]).all()  # same pile, ground truth by the same exact path
    assert not np.array_equal(a, b)  # ... but the image is Cycles'
    objects, table = ib["instance"] > 1, ib["instance"] == 1
    assert objects.sum() > 20 and abs(float(b[objects].mean()) - float(b[table].mean())) > 3
    move = {"kind": "move", "move": (0.03, 0.0, 0.0)}
    b2, *_, ib2 = cyc.step(move)
    ia2 = ray.step(move)[-1]
    assert np.allclose(ia2["flow"], ib2["flow"]) and not np.array_equal(b, b2)
    assert len(cyc.frames) == 2 and cyc.frames[1]["rgb"].dtype == np.float32
    ray.close(), cyc.close()
    with pytest.raises(ValueError, match="renderer"):
        PileEnv("rocks", renderer="eevee")
