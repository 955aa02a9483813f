"""TinyDepth end to end on a tiny rendered dataset with a ToF: loader adapter, train/resume, eval, predict."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from tinydepth.augment import AugmentConfig
from tinydepth.cli import main
from tinydepth.data import TinyDepthPairs, regular_zones
from tinydepth.evaluate import DepthMetrics, l5_baseline
from tinydepth.losses import LossConfig
from tinydepth.train import TrainConfig, load_model, train
from worldgen.format import read_exr

SIZE = 32


@pytest.fixture(scope="module")
def tof_dataset(tmp_path_factory, render_tiny):
    return render_tiny(
        tmp_path_factory.mktemp("td"),
        [
            "dataset.scenes=2",
            "dataset.frames=3",
            "camera.resolution=[40,40]",
            "camera.fov=45",
            'sensors=[{kind="tof", name="l5", samples_per_zone=4}]',
        ],
    )


def test_pairs_from_the_loader(tof_dataset):
    ds = TinyDepthPairs(tof_dataset, SIZE)
    assert len(ds) == 2 * 2
    item = ds[0]
    assert item["input"].shape == (8, SIZE, SIZE) and item["depth"].shape == (2, SIZE, SIZE)
    assert torch.equal(item["zones"], regular_zones(SIZE, SIZE, 8))  # 45° ToF on a 45° square camera
    # the painted ToF channel is the reading over its 4x4-pixel zones
    assert torch.allclose(item["input"][6, :4, :4], item["l5"][0, 0, 0].expand(4, 4))
    valid = item["valid"]
    assert valid.any() and torch.all(item["depth"][valid] <= 4.0)
    aug = TinyDepthPairs(tof_dataset, SIZE, AugmentConfig(), seed=1)[0]
    assert aug["input"].shape == (8, SIZE, SIZE)


def test_dataset_without_tof_is_refused(tmp_path, capsys, render_tiny):
    plain = render_tiny(tmp_path, ["dataset.scenes=1", "dataset.frames=2"])
    assert main(["eval", str(plain), "--size", "32"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "tof_depth" in err


def test_l5_baseline_is_bilinear_between_zone_centres():
    g = torch.Generator().manual_seed(0)
    values = torch.rand(1, 8, 8, generator=g) * 3 + 0.5
    valid = torch.ones(1, 8, 8, dtype=torch.bool)
    base = l5_baseline(values, valid, regular_zones(40, 40, 8))  # 5 px zones: a 5 px box on nearest = tent
    ref = F.interpolate(values[None].double(), size=(40, 40), mode="bilinear", align_corners=False)[0]
    assert torch.allclose(base[0, 3:-3, 3:-3].double(), ref[0, 3:-3, 3:-3], atol=1e-5)
    valid[0, 2, 2] = False  # an invalid zone takes its neighbours' mean
    holes = l5_baseline(torch.full((1, 8, 8), 2.0), valid, regular_zones(40, 40, 8))
    assert torch.allclose(holes, torch.full_like(holes, 2.0))


def test_depth_metrics_hand_computed():
    m = DepthMetrics()
    pred, gt = torch.tensor([1.0, 2.0, 2.0, 9.0]), torch.tensor([1.0, 1.0, 2.5, 3.0])
    m.add(pred, gt, torch.tensor([True, True, True, False]))
    s = m.summary()
    assert s["rmse"] == pytest.approx(np.sqrt((0 + 1 + 0.25) / 3))
    assert s["rel"] == pytest.approx((0 + 1 + 0.2) / 3)
    # ratios 1, 2, 1.25: 1.25 is not < 1.25; 2 is not < 1.25^3 = 1.953
    assert (s["delta1"], s["delta2"], s["delta3"]) == pytest.approx((1 / 3, 2 / 3, 2 / 3))


def _cfg(data, out, epochs):
    return TrainConfig(
        data=str(data),
        out=str(out),
        model="tinydepth-s",
        size=SIZE,
        epochs=epochs,
        batch_size=2,
        seed=3,
        loss=LossConfig(),
        augment=AugmentConfig(size=SIZE),
    )


def test_train_logs_and_resume_is_exact(tof_dataset, tmp_path):
    straight = train(_cfg(tof_dataset, tmp_path / "a", 2), log=lambda *_: None)
    train(_cfg(tof_dataset, tmp_path / "b", 1), log=lambda *_: None)
    resumed = train(_cfg(tof_dataset, tmp_path / "b", 2), resume=True, log=lambda *_: None)
    a, b = load_model(straight).state_dict(), load_model(resumed).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    log = json.loads((tmp_path / "b" / "log.json").read_text())
    assert [r["epoch"] for r in log] == [0, 1] and all(np.isfinite(r["train_total"]) for r in log)
    assert (tmp_path / "b" / "log.csv").read_text().splitlines()[0].startswith("epoch,train_regression")
    with pytest.raises(ValueError, match="--resume"):
        train(_cfg(tof_dataset, tmp_path / "a", 2), log=lambda *_: None)


def test_zone_fit_trains_on_crops_and_is_kept_by_the_checkpoint(tof_dataset, tmp_path):
    from dataclasses import replace

    cfg = replace(_cfg(tof_dataset, tmp_path / "z", 1), zone_fit=0.15)
    model = load_model(train(cfg, log=lambda *_: None))
    assert model.zonefit is not None and model.zonefit.kappa == 0.15  # what eval, predict and flybench load
    row = json.loads((tmp_path / "z" / "log.json").read_text())[0]
    assert np.isfinite(row["train_raw"]) and row["train_total"] > row["train_raw"]  # both depths are trained
    with pytest.raises(ValueError, match="zone_fit was 0.15"):  # another kappa is another run
        train(replace(cfg, zone_fit=0.4, epochs=2), resume=True, log=lambda *_: None)
    with pytest.raises(ValueError, match="kappa"):
        train(replace(cfg, out=str(tmp_path / "bad"), zone_fit=-1.0), log=lambda *_: None)


def test_training_switches_determinism_on_only_while_it_runs(tof_dataset, tmp_path):
    inside = []
    rng_before = torch.get_rng_state()
    assert not torch.are_deterministic_algorithms_enabled()
    train(
        _cfg(tof_dataset, tmp_path / "a", 1), log=lambda *_: inside.append(torch.are_deterministic_algorithms_enabled())
    )
    assert inside and all(inside)
    assert not torch.are_deterministic_algorithms_enabled()
    assert torch.equal(torch.get_rng_state(), rng_before)  # the caller's global RNG, untouched by the run's seeding
    with pytest.raises(ValueError, match="--resume"):  # a run that fails restores them too
        train(_cfg(tof_dataset, tmp_path / "a", 1), log=lambda *_: None)
    assert not torch.are_deterministic_algorithms_enabled()


def test_eval_and_predict_commands(tof_dataset, tmp_path, capsys):
    run = tmp_path / "run"
    assert (
        main(
            [
                "train",
                str(tof_dataset),
                "--out",
                str(run),
                "--model",
                "tinydepth-s",
                "--size",
                str(SIZE),
                "--epochs",
                "1",
                "--batch-size",
                "2",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "eval",
                str(tof_dataset),
                "--checkpoint",
                str(run / "model.pt"),
                "--size",
                str(SIZE),
                "--json",
                str(tmp_path / "m.json"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "l5_smooth" in out and "thesis: TinyDepth (l2)" in out
    res = json.loads((tmp_path / "m.json").read_text())["results"]
    assert set(res) == {"tinydepth", "l5_smooth"} and 0 <= res["tinydepth"]["delta1"] <= 1

    rng = np.random.default_rng(0)
    for k in (1, 2):
        cv2.imwrite(str(tmp_path / f"c{k}.png"), rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
        np.savetxt(tmp_path / f"t{k}.txt", rng.uniform(0.5, 3.5, (8, 8)))
    prefix = tmp_path / "pred"
    assert (
        main(
            [
                "predict",
                str(tmp_path / "c1.png"),
                str(tmp_path / "c2.png"),
                str(tmp_path / "t1.txt"),
                str(tmp_path / "t2.txt"),
                "--checkpoint",
                str(run / "model.pt"),
                "--out",
                str(prefix),
                "--size",
                str(SIZE),
            ]
        )
        == 0
    )
    exr = read_exr(tmp_path / "pred.exr")
    assert set(exr) == {"C1.Z", "C2.Z"} and exr["C1.Z"].shape == (SIZE, SIZE)
    assert np.all((exr["C1.Z"] > 0) & (exr["C1.Z"] < 4))
    assert cv2.imread(str(tmp_path / "pred.png")).shape == (SIZE, 2 * SIZE, 3)

    np.savetxt(tmp_path / "bad.txt", np.ones((3, 5)))
    capsys.readouterr()
    assert (
        main(
            [
                "predict",
                str(tmp_path / "c1.png"),
                str(tmp_path / "c2.png"),
                str(tmp_path / "bad.txt"),
                str(tmp_path / "t2.txt"),
                "--checkpoint",
                str(run / "model.pt"),
                "--out",
                str(tmp_path / "x"),
                "--size",
                str(SIZE),
            ]
        )
        == 1
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.txt" in err and "8x8" in err
    assert not (tmp_path / "x.exr").exists()


def test_eval_with_thesis_tof_noise_is_reproducible(tof_dataset, tmp_path, capsys):
    args = ["eval", str(tof_dataset), "--size", str(SIZE)]
    assert main(args + ["--json", str(tmp_path / "exact.json")]) == 0
    noisy = args + ["--l5-noise", "thesis", "--l5-drop-p", "0", "--noise-seed", "4"]
    assert main(noisy + ["--json", str(tmp_path / "a.json")]) == 0
    assert main(noisy + ["--json", str(tmp_path / "b.json")]) == 0
    exact, a, b = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("exact", "a", "b"))
    assert a == b  # fixed seed: the same noise every time
    assert exact["l5_noise"] is None and a["l5_noise"] == {"sigmas": [0.4, 0.8, 1.2], "drop_p": 0.0, "seed": 4}
    assert a["results"]["l5_smooth"]["rmse"] > exact["results"]["l5_smooth"]["rmse"] + 0.1
    # the network and the baseline see the same noisy reading: the painted input is the noisy l5
    ds = TinyDepthPairs(tof_dataset, SIZE, None, seed=4, noise_cfg=AugmentConfig(l5_drop_p=0.0))
    item, clean = ds[0], TinyDepthPairs(tof_dataset, SIZE, None)[0]
    assert not torch.equal(item["l5"], clean["l5"])
    assert torch.allclose(item["input"][6, :4, :4], item["l5"][0, 0, 0].expand(4, 4))
    capsys.readouterr()
    assert main(args + ["--l5-noise", "thesis", "--l5-drop-p", "2"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--l5-drop-p" in err
