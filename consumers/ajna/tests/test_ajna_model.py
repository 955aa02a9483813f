"""Network sizes (the thesis's 2.72 M / 6.3 GFLOPs), any-size inference, int8 export with the loss preset."""

import pytest
import torch

from ajna.model import CONFIGS, Ajna, flops, parameter_count, predict_padded
from ajna.predict import Predictor, export_torchscript
from ajna.quantize import int8
from ajna.uncertainty import make_loss


def test_sizes():
    big, small = Ajna(CONFIGS["ajna"]), Ajna(CONFIGS["ajna-s"])
    assert parameter_count(big) == 2_722_012  # thesis: 2.72 M
    assert parameter_count(small) == 120_884
    assert flops(big) == pytest.approx(6.3e9, rel=0.02)  # thesis: ~6.3 GFLOPs at 320x240
    assert flops(small) < 0.15 * flops(big)


def test_any_size_and_outputs():
    torch.manual_seed(0)
    model = Ajna(CONFIGS["ajna-s"]).eval()
    x = torch.rand(2, 6, 37, 50)
    out = predict_padded(model, x, model.config.multiple)
    assert out.shape == (2, 4, 37, 50)
    with pytest.raises(RuntimeError):
        model(x)  # the raw network needs a multiple of 16; predict_padded is the way in


@pytest.mark.slow  # torch.ao FX prepare/convert and tracing: tens of seconds on a loaded machine
def test_int8_torchscript_roundtrip(tmp_path):
    torch.manual_seed(0)
    model = Ajna(CONFIGS["ajna-s"]).eval()
    with torch.no_grad():  # a non-trivial head so the outputs are not all zero
        model.head.weight.normal_(0, 0.05)
    calib = [torch.rand(1, 6, 48, 64) for _ in range(4)]
    q = int8(model, calib)
    loss = make_loss("kendall")
    export_torchscript(q, loss, model.config.multiple, calib[0], tmp_path / "q.pt")
    p = Predictor.from_torchscript(tmp_path / "q.pt")
    assert p.loss.name == "kendall" and p.multiple == 16
    x = torch.rand(1, 6, 48, 64)
    flow_q, ups_q, _ = p(x)
    flow_f, ups_f, _ = Predictor(model, loss, 16)(x)
    scale = float(torch.cat([flow_f, ups_f], 1).abs().max())
    assert scale > 0
    assert float((flow_q - flow_f).abs().max()) < 0.2 * scale
    with pytest.raises(ValueError, match="not multiples"):
        int8(model, [torch.rand(1, 6, 40, 64)])
    torch.jit.save(torch.jit.trace(model, x), str(tmp_path / "plain.pt"))
    with pytest.raises(ValueError, match="not an exported Ajna model"):
        Predictor.from_torchscript(tmp_path / "plain.pt")
