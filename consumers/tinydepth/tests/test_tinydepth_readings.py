"""The ToF reading models TinyDepth trains and evaluates with (exact, realistic, thesis), the curriculum that
mixes them, the prior-trust loss and the edge metrics."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
import torch

from tinydepth.augment import AugmentConfig
from tinydepth.cli import main
from tinydepth.data import READINGS, TinyDepthPairs
from tinydepth.evaluate import edge_mask, evaluate, read_mask
from tinydepth.losses import trust_loss
from tinydepth.train import load_model
from worldgen.data import WorldGenDataset

SIZE = 32


def test_each_reading_model_reads_what_the_dataset_stores(realistic_dataset):
    raw = WorldGenDataset(realistic_dataset, ["tof_depth", "tof_exact"], pairs=True)[0]
    exact = TinyDepthPairs(realistic_dataset, SIZE, reading="exact")[0]
    real = TinyDepthPairs(realistic_dataset, SIZE, reading="realistic")[0]
    assert torch.equal(exact["l5"][0], raw["frame0"]["tof_exact"].reshape(8, 8).float())
    assert torch.equal(real["l5"][1], raw["frame1"]["tof_depth"].reshape(8, 8).float())
    noise = AugmentConfig(size=SIZE, l5_drop_p=0.0)
    thesis = TinyDepthPairs(realistic_dataset, SIZE, None, seed=2, noise_cfg=noise, reading="thesis")
    a, b = thesis[0], thesis[0]
    assert torch.equal(a["l5"], b["l5"])  # one fixed draw per pair
    v = exact["l5_valid"]
    assert v.any() and not torch.allclose(a["l5"][v], exact["l5"][v])  # the exact reading plus noise


def test_realistic_reading_needs_a_realistic_dataset(exact_dataset, capsys):
    with pytest.raises(ValueError, match=r"\[sensors.realistic\]"):
        TinyDepthPairs(exact_dataset, SIZE, reading="realistic")[0]
    assert main(["eval", str(exact_dataset), "--size", str(SIZE), "--l5-noise", "realistic"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "realistic" in err[0]
    # on an exact dataset "exact" is its stored reading
    a = TinyDepthPairs(exact_dataset, SIZE, reading="exact")[0]
    assert torch.equal(a["l5"], TinyDepthPairs(exact_dataset, SIZE)[0]["l5"])


def test_curriculum_draws_each_model_by_its_weight_and_noises_only_thesis_pairs(realistic_dataset):
    aug = AugmentConfig(size=SIZE, l5_drop_p=0.0)
    mix = TinyDepthPairs(realistic_dataset, SIZE, aug, seed=1, reading_mix=(1.0, 1.0, 2.0))
    picks = Counter()
    for epoch in range(150):
        mix.set_epoch(epoch)
        picks.update(mix.reading_for(i) for i in range(len(mix)))
    n = sum(picks.values())
    assert set(picks) == set(READINGS)
    assert abs(picks["thesis"] / n - 0.5) < 0.05 and abs(picks["exact"] / n - 0.25) < 0.05
    only = {
        r: TinyDepthPairs(realistic_dataset, SIZE, aug, seed=1, reading_mix=w)
        for r, w in [("exact", (1, 0, 0)), ("realistic", (0, 1, 0))]
    }
    clean = AugmentConfig(size=SIZE, l5_noise_p=0.0, l5_drop_p=0.0)
    for r, ds in only.items():  # same geometry draws as a plain augmented set, no ToF noise
        ref = TinyDepthPairs(realistic_dataset, SIZE, clean, seed=1, reading=r)
        assert torch.equal(ds[0]["l5"], ref[0]["l5"]) and torch.equal(ds[0]["input"], ref[0]["input"])
    with pytest.raises(ValueError, match="reading mix"):
        TinyDepthPairs(realistic_dataset, SIZE, aug, reading_mix=(1.0, -1.0, 0.0))


def test_trust_loss_is_the_error_beyond_the_prior():
    gt = torch.full((1, 2, 4, 4), 2.0)
    valid = torch.ones_like(gt, dtype=torch.bool)
    prior = gt + 0.1
    assert float(trust_loss(prior, prior, gt, valid)) == 0.0
    assert float(trust_loss(gt, prior, gt, valid)) == 0.0  # better than the prior: no penalty
    worse = gt + 0.5
    assert float(trust_loss(worse, prior, gt, valid)) == pytest.approx(0.4 / 2.0)  # relative to the depth


def test_edge_mask_is_three_pixels_either_side_of_a_depth_step():
    depth = torch.ones(1, 16, 16)
    depth[..., 8:] = 1.5
    m = edge_mask(depth, torch.ones_like(depth, dtype=torch.bool))
    assert m[0, 0].nonzero().flatten().tolist() == list(range(4, 12))  # pixels 7 and 8, plus 3 each side
    small = depth.clone()
    small[..., 8:] = 1.02  # a 2 % step is a slope, not an occlusion
    assert not edge_mask(small, torch.ones_like(depth, dtype=torch.bool)).any()


def test_read_and_silent_pixels_split_the_error_by_the_zones_validity():
    zones = torch.arange(4).reshape(2, 2).repeat_interleave(4, 0).repeat_interleave(4, 1)[None]  # 2x2 zones of 4 px
    l5_valid = torch.tensor([[[[True, False], [True, True]], [[True, True], [True, True]]]])  # view 0: zone 1 silent
    read = read_mask(l5_valid, zones)
    assert int((~read[0, 0]).sum()) == 16 and not read[0, 0, :4, 4:].any() and read[0, 1].all()
    assert not read_mask(l5_valid, torch.where(zones == 3, -1, zones))[0, 1, 4:, 4:].any()  # outside the fov
    gt = torch.full((1, 2, 8, 8), 2.0)
    pred = gt.clone()
    pred[0, 0, :4, 4:] = 3.0  # wrong only where view 0 has no reading

    class Fixed(torch.nn.Module):
        def forward(self, x):
            return pred

    batch = {
        "input": torch.zeros(1, 8, 8, 8),
        "depth": gt,
        "valid": torch.ones_like(gt, dtype=torch.bool),
        "l5": torch.full((1, 2, 2, 2), 2.0),
        "l5_valid": l5_valid,
        "zones": zones,
    }
    m = evaluate(Fixed(), [batch], torch.device("cpu"))
    net, base = m["tinydepth"], m["l5_smooth"]
    assert net["read_pixels"] + net["silent_pixels"] == net["pixels"] == 128 and net["silent_pixels"] == 16
    assert net["read_rel"] == 0.0 and net["silent_rel"] == pytest.approx(0.5) and net["rel"] == pytest.approx(0.5 / 8)
    assert base["silent_rel"] == pytest.approx(0.0)  # the silent zone filled from its neighbours' 2 m


def test_train_on_a_mix_export_and_evaluate_under_every_reading(realistic_dataset, exact_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    args = [
        "train",
        str(realistic_dataset),
        str(exact_dataset),
        "--out",
        str(run),
        "--model",
        "tinydepth-s",
        "--size",
        str(SIZE),
        "--epochs",
        "1",
        "--batch-size",
        "4",
        "--reading-mix",
        "0,1,1",
        "--trust-weight",
        "0.5",
        "--threads",
        "1",
    ]
    assert main(args) == 1  # the exact dataset has no realistic reading
    assert "[sensors.realistic]" in capsys.readouterr().err
    args[1:3] = [str(realistic_dataset), str(realistic_dataset)]
    assert main(args) == 0
    log = json.loads((run / "log.json").read_text())
    assert "train_trust" in log[0] and np.isfinite(log[0]["train_trust"])
    int8 = tmp_path / "int8.pt"
    assert (
        main(
            [
                "export",
                str(run / "model.pt"),
                "--data",
                str(realistic_dataset),
                "--size",
                str(SIZE),
                "--calibration",
                "2",
                "--out",
                str(int8),
            ]
        )
        == 0
    )
    for reading in ("none", "realistic", "thesis"):
        out = tmp_path / f"{reading}.json"
        assert (
            main(
                [
                    "eval",
                    str(realistic_dataset),
                    "--checkpoint",
                    str(run / "model.pt"),
                    "--size",
                    str(SIZE),
                    "--l5-noise",
                    reading,
                    "--json",
                    str(out),
                ]
            )
            == 0
        )
        res = json.loads(out.read_text())
        assert res["reading"] == {"none": "exact"}.get(reading, reading)
        assert {"edge_delta1", "edge_rmse"} <= set(res["results"]["tinydepth"]) and res["results"]["l5_smooth"]
    assert main(["eval", str(realistic_dataset), "--torchscript", str(int8), "--size", str(SIZE)]) == 0
    assert load_model(run / "model.pt").config.tof_residual


def test_rel_regression_is_the_mean_relative_error():
    from tinydepth.losses import regression_loss

    pred, gt = torch.tensor([[1.1, 2.0, 9.0]]), torch.tensor([[1.0, 4.0, float("inf")]])
    valid = torch.tensor([[True, True, False]])
    assert float(regression_loss(pred, gt, valid, "rel")) == pytest.approx((0.1 / 1.0 + 2.0 / 4.0) / 2)
