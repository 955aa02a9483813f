"""The scene model rejects what no renderer could encode: ids clash with the background, bad shapes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from worldgen.scene import Material, SceneObject


def _object(**kw) -> SceneObject:
    args = dict(
        name="box",
        mesh=trimesh.creation.box(),
        poses=np.eye(4)[None].repeat(2, axis=0),
        instance_id=1,
        semantic_class=1,
        material=Material("m", (0.5, 0.5, 0.5)),
    )
    args.update(kw)
    return SceneObject(**args)


@pytest.mark.parametrize("instance_id", [0, -1])
def test_an_instance_id_below_one_is_rejected_because_zero_is_the_background(instance_id):
    with pytest.raises(ValueError, match=r"object 'box': instance_id must be >= 1 \(0 is background\)"):
        _object(instance_id=instance_id)


def test_instance_id_one_and_a_visibility_track_are_accepted():
    obj = _object(instance_id=1, visible=np.array([True, False]))
    assert obj.visible_at(0) and not obj.visible_at(1)


def test_poses_and_visibility_must_match_the_frame_count():
    with pytest.raises(ValueError, match="poses must be"):
        _object(poses=np.eye(4))
    with pytest.raises(ValueError, match="visible must be a bool array of shape"):
        _object(visible=np.array([True]))
