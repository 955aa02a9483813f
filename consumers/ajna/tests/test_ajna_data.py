"""The loader adapter: reprojected flow reproduces flow_fw; augmentation keeps the label consistent and is
deterministic; datasets without flow fail with one line naming the missing modality."""

import numpy as np
import pytest
import torch

from ajna.data import AjnaPairs, augment


def test_reprojection_reproduces_flow_fw_and_covers_occlusions(pile):
    ds = AjnaPairs(pile, full=True)
    assert len(ds) == 4  # 2 scenes x (3 frames - 1)
    occluded = 0
    for i in range(len(ds)):
        it = ds[i]
        v = it["valid"]
        assert v.any() and (it["full_valid"] | ~v).all()  # every valid pixel has a reprojected flow
        err = (it["flow_full"] - it["flow"]).norm(dim=0)[v]
        assert float(err.max()) < 1e-3
        occluded += int((it["full_valid"] & ~v).sum())
        assert it["boundary"].any()
    assert occluded > 0


def test_augment_flip_negates_u_and_is_deterministic(pile):
    ds = AjnaPairs(pile, augment=True, crop=(48, 32), seed=3)
    a, b = ds[1], ds[1]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert a["input"].shape == (6, 32, 48) and a["flow"].shape == (2, 32, 48)
    ds.set_epoch(1)
    assert not torch.equal(ds[1]["input"], a["input"])

    x = torch.rand(6, 4, 5)
    flow = torch.randn(2, 4, 5)
    item = {"input": x, "flow": flow, "valid": torch.ones(4, 5, dtype=torch.bool)}
    for seed in range(20):
        rng = np.random.default_rng(seed)
        flipped = rng.random() < 0.5
        out = augment(item, None, np.random.default_rng(seed))
        expect = flow.flip(-1) * torch.tensor([-1.0, 1.0])[:, None, None] if flipped else flow
        assert torch.equal(out["flow"], expect)
    with pytest.raises(ValueError, match="crop"):
        augment(item, (6, 4), np.random.default_rng(0))


def test_missing_flow_is_one_line(tmp_path, render_pile):
    out = render_pile(tmp_path / "noflow", ["outputs.flow_fw=false", "dataset.scenes=1", "dataset.frames=2"])
    with pytest.raises(ValueError, match=r"needs the modalities \['flow_fw', 'flow_fw_valid'\]"):
        AjnaPairs(out)


def test_static_pairs_are_frame_f_twice_with_zero_flow(pile):
    plain = AjnaPairs(pile, augment=True, crop=(48, 32), seed=3)
    none = AjnaPairs(pile, augment=True, crop=(48, 32), seed=3, static=0.0)
    assert all(torch.equal(plain[1][k], none[1][k]) for k in plain[1])  # static = 0 draws what it drew before

    x = torch.rand(6, 8, 10)
    item = {"input": x, "flow": torch.randn(2, 8, 10), "valid": torch.zeros(8, 10, dtype=torch.bool)}
    made = 0
    for seed in range(40):
        out = augment(item, None, np.random.default_rng(seed), static=0.5)
        if np.random.default_rng(seed).random() < 0.5:  # the first draw decides
            made += 1
            assert not out["flow"].any() and out["valid"].all()
            diff = (out["input"][:3] - out["input"][3:]).abs()
            assert 0 < float(diff.max()) < 0.1  # the same frame, each copy with its own sensor noise
        else:
            assert out["flow"].abs().sum() > 0 and not out["valid"].any()
    assert 5 < made < 35
    with pytest.raises(ValueError, match=r"static pairs: 1.0 is not a share"):
        AjnaPairs(pile, augment=True, static=1.0)


def test_full_target_labels_occluded_pixels_and_augments_them_like_the_valid_ones(pile):
    evald, full = AjnaPairs(pile, full=True), AjnaPairs(pile, target="full")
    occluded = 0
    for i in range(len(full)):
        e, f = evald[i], full[i]
        assert torch.equal(f["valid"], e["valid"] | e["full_valid"])
        assert torch.equal(f["flow"], torch.where(e["valid"][None], e["flow"], e["flow_full"]))
        assert torch.equal(f["input"], e["input"])
        occluded += int((f["valid"] & ~e["valid"]).sum())
    assert occluded > 0  # the label reaches pixels flow_fw_valid drops

    # augmented: the same draws (crop, flip, jitter, static pairs) as the valid target, applied to the new label
    for static in (0.0, 0.5):
        plain = AjnaPairs(pile, augment=True, crop=(48, 32), seed=3, static=static)
        more = AjnaPairs(pile, augment=True, crop=(48, 32), seed=3, static=static, target="full")
        extra = 0
        for i in range(len(more)):
            p, m = plain[i], more[i]
            assert torch.equal(p["input"], m["input"])
            assert (m["valid"] | ~p["valid"]).all()
            assert torch.allclose(m["flow"][:, p["valid"]], p["flow"][:, p["valid"]])
            extra += int((m["valid"] & ~p["valid"]).sum())
        assert extra > 0 or static > 0


def test_full_target_needs_depth_and_ids(tmp_path, render_pile):
    out = render_pile(tmp_path / "nodepth", ["outputs.depth=false", "dataset.scenes=1", "dataset.frames=2"])
    AjnaPairs(out)  # the valid target does not need them
    with pytest.raises(ValueError, match=r"needs the modalities \['depth'\] \(target full reprojects"):
        AjnaPairs(out, target="full")
    with pytest.raises(ValueError, match=r"target: unknown 'all'"):
        AjnaPairs(out, target="all")


def test_occluded_weight_weighs_only_the_pixels_flow_fw_valid_drops(pile):
    plain, heavy = AjnaPairs(pile, target="full"), AjnaPairs(pile, target="full", occluded_weight=5.0)
    evald = AjnaPairs(pile, full=True)
    for i in range(len(heavy)):
        p, h, e = plain[i], heavy[i], evald[i]
        occ = e["full_valid"] & ~e["valid"]
        assert h["valid"].dtype == torch.float32 and torch.equal(h["flow"], p["flow"])
        assert (h["valid"][e["valid"]] == 1).all() and (h["valid"][occ] == 5).all()
        assert (h["valid"][~p["valid"]] == 0).all()
    with pytest.raises(ValueError, match="occluded weight: 5.0 needs target full"):
        AjnaPairs(pile, occluded_weight=5.0)
    with pytest.raises(ValueError, match="occluded weight: 0.0"):
        AjnaPairs(pile, target="full", occluded_weight=0.0)
