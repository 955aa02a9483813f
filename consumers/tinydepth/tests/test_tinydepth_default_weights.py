"""The shipped TinyDepth-S weights: predict works without --checkpoint, both files fit the size budget, and
the int8 export computes what the float model does."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from tinydepth.cli import main
from tinydepth.data import TinyDepthPairs
from tinydepth.predict import DEFAULT_CHECKPOINT, DEFAULT_INT8
from tinydepth.quantize import load_exported
from tinydepth.train import load_model
from worldgen.format import read_exr

MAX_BYTES = 12 * 1024 * 1024


def test_shipped_files_fit_the_budget_and_are_tinydepth_s():
    assert 0 < DEFAULT_CHECKPOINT.stat().st_size <= MAX_BYTES and 0 < DEFAULT_INT8.stat().st_size <= MAX_BYTES
    model = load_model(DEFAULT_CHECKPOINT)
    assert sum(p.numel() for p in model.parameters()) == 159_962 and model.config.tof_residual


def test_predict_without_checkpoint_uses_the_shipped_weights(tmp_path):
    rng = np.random.default_rng(0)
    for k in (1, 2):
        cv2.imwrite(str(tmp_path / f"c{k}.png"), rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
        np.savetxt(tmp_path / f"t{k}.txt", np.full((8, 8), 1.5))
    out = tmp_path / "pred"
    assert (
        main(
            [
                "predict",
                str(tmp_path / "c1.png"),
                str(tmp_path / "c2.png"),
                str(tmp_path / "t1.txt"),
                str(tmp_path / "t2.txt"),
                "--out",
                str(out),
                "--size",
                "64",
            ]
        )
        == 0
    )
    depth = read_exr(out.with_suffix(".exr"))
    d = np.stack([depth["C1.Z"], depth["C2.Z"]])
    assert d.shape == (2, 64, 64) and np.isfinite(d).all() and (d > 0).all() and (d < 4).all()


def test_shipped_int8_follows_the_float_model(realistic_dataset):
    model, q = load_model(DEFAULT_CHECKPOINT).eval(), load_exported(DEFAULT_INT8)
    ds = TinyDepthPairs(realistic_dataset, 64, reading="realistic")
    with torch.no_grad():
        x = torch.stack([ds[i]["input"] for i in range(len(ds))])
        f, i = model(x), q(x)
    assert float((f - i).abs().mean()) < 0.05  # metres; the int8 RMSE is measured in bench/
