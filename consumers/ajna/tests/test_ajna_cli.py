"""The ``ajna`` command end to end on the tiny pile: predict's files, eval's JSON and sheet (and plot's from the
JSON), apply pile, one-line errors."""

import json

import cv2
import numpy as np
import pytest
import torch

from ajna.cli import main
from ajna.model import CONFIGS, Ajna
from ajna.plot import SIZE
from ajna.train import save_model
from ajna.uncertainty import make_loss


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    model = Ajna(CONFIGS["ajna-s"])
    with torch.no_grad():
        model.head.weight.normal_(0, 0.05)
    path = tmp_path_factory.mktemp("ck") / "model.pt"
    save_model(path, model.eval(), make_loss("ajna"))
    return path


def test_predict_writes_npz_and_pngs(tmp_path, checkpoint):
    rng = np.random.default_rng(0)
    a = (rng.random((30, 41, 3)) * 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), a)
    cv2.imwrite(str(tmp_path / "b.png"), np.roll(a, 2, axis=1))
    assert (
        main(
            [
                "predict",
                str(tmp_path / "a.png"),
                str(tmp_path / "b.png"),
                "--out",
                str(tmp_path / "p"),
                "--checkpoint",
                str(checkpoint),
            ]
        )
        == 0
    )
    npz = np.load(tmp_path / "p.npz")
    assert npz["flow"].shape == (30, 41, 2) and npz["flow"].dtype == np.float32
    assert npz["uncertainty"].shape == (30, 41, 2) and (npz["uncertainty"] > 0).all()
    for name in ("p_flow.png", "p_uncertainty.png"):
        assert cv2.imread(str(tmp_path / name)).shape == (30, 41, 3)


def test_errors_are_one_line(tmp_path, checkpoint, pile, capsys):
    assert (
        main(
            [
                "predict",
                str(tmp_path / "nope.png"),
                str(tmp_path / "nope.png"),
                "--out",
                str(tmp_path / "x"),
                "--checkpoint",
                str(checkpoint),
            ]
        )
        == 1
    )
    err = capsys.readouterr().err.strip()
    assert err.startswith("ajna predict: error:") and "nope.png" in err and "\n" not in err
    assert not list(tmp_path.glob("x*"))
    assert main(["apply", "dodge", str(pile), "--checkpoint", str(checkpoint)]) == 1
    err = capsys.readouterr().err.strip()
    assert "imo_mask" in err and "\n" not in err
    assert main(["eval", str(tmp_path), "--checkpoint", str(checkpoint)]) == 1
    assert capsys.readouterr().err.startswith("ajna eval: error:")


def test_eval_and_apply_pile(tmp_path, checkpoint, pile, capsys):
    sheet = tmp_path / "sheet.png"
    eval_args = ["eval", str(pile), "--checkpoint", str(checkpoint), "--json", str(tmp_path / "m.json")]
    assert main([*eval_args, "--plot", str(sheet)]) == 0
    out = capsys.readouterr().out
    assert "dis_medium" in out and "farneback" in out
    res = json.loads((tmp_path / "m.json").read_text())
    assert res["pairs"] == 4 and {"ajna", "dis_medium", "farneback", "zero_flow"} == set(res["methods"])
    assert all(len(res["methods"][m]["sparsification"]) == len(res["fractions"]) for m in ("ajna", "farneback"))
    # the sheet redrawn from the saved JSON, without recomputing, is the one eval drew
    assert main(["plot", str(tmp_path / "m.json"), "--out", str(tmp_path / "again.png")]) == 0
    assert (tmp_path / "again.png").read_bytes() == sheet.read_bytes()
    assert cv2.imread(str(sheet)).shape == (SIZE[1], SIZE[0], 3)
    # a folder that is not there fails before the evaluation, and nothing is written
    assert main([*eval_args[:-1], str(tmp_path / "m2.json"), "--plot", str(tmp_path / "no" / "s.png")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("ajna eval: error:") and "--plot" in err and not (tmp_path / "m2.json").exists()
    (tmp_path / "old.json").write_text(json.dumps({k: v for k, v in res.items() if k != "fractions"}))
    assert main(["plot", str(tmp_path / "old.json"), "--out", str(tmp_path / "old.png")]) == 1
    err = capsys.readouterr().err.strip()
    assert "old.json" in err and "fractions" in err and "\n" not in err and not (tmp_path / "old.png").exists()
    assert main(["apply", "pile", str(pile), "--checkpoint", str(checkpoint), "--json", str(tmp_path / "a.json")]) == 0
    table = json.loads((tmp_path / "a.json").read_text())
    assert set(table["methods"]) == {"ajna", "dis_medium", "dis_residual", "farneback", "ground_truth"}
    # one view per scene has both neighbours (3 frames)
    assert all(0.0 <= r["value"] <= 1.0 and r["trials"] == 2 for r in table["methods"].values())


@pytest.mark.slow  # torch.ao FX quantisation and tracing
def test_export_then_eval_torchscript(tmp_path, checkpoint, pile, capsys):
    assert (
        main(
            [
                "export",
                str(pile),
                "--checkpoint",
                str(checkpoint),
                "--out",
                str(tmp_path / "q.pt"),
                "--calibration",
                "2",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "eval",
                str(pile),
                "--torchscript",
                str(tmp_path / "q.pt"),
                "--no-baselines",
                "--json",
                str(tmp_path / "m.json"),
            ]
        )
        == 0
    )
    res = json.loads((tmp_path / "m.json").read_text())
    assert set(res["methods"]) == {"ajna-torchscript", "zero_flow"}


def test_shipped_checkpoint():
    from ajna.predict import DEFAULT_CHECKPOINT, Predictor

    assert DEFAULT_CHECKPOINT.stat().st_size <= 12_000_000
    p = Predictor.from_checkpoint()
    assert p.loss.name == "ajna" and p.model.config == CONFIGS["ajna-s"]
    flow, ups, std = p(torch.rand(1, 6, 24, 40))
    assert flow.shape == ups.shape == std.shape == (1, 2, 24, 40) and torch.isfinite(flow).all()
