"""int8 post-training quantisation and TorchScript export with PyTorch's own quantisation (torch.ao).

The thesis used TensorFlow's dynamic-range quantisation (int8 weights, float activations). PyTorch's
dynamic quantisation of Conv2d exists (``torch.ao.nn.quantized.dynamic.Conv2d``) but is numerically
unusable in torch 2.x (it warns so itself; errors of the order of the output on a two-layer net), so
we use torch.ao FX *static* post-training quantisation instead: int8 weights (per-channel) *and*
int8 activations, calibrated on a few real inputs, on the x86 backend. It is the stricter scheme;
the head (last conv + sigmoid, and the ToF prior and residual output) stays float so the metric depth keeps
sub-centimetre resolution.
A ZoneFit layer (model.py) stays float and outside the FX graph: its per-zone gathers are data-dependent
indexing that FX cannot trace, and it has nothing to quantise; the int8 network is followed by it.
The quantised graph is exported with ``torch.jit.trace`` and saved as a TorchScript file that loads
without this package (``torch.jit.load``).
"""

from __future__ import annotations

import copy
import io
import warnings
from pathlib import Path

import torch
from torch import nn


class WithZoneFit(nn.Module):
    """An (int8) network followed by the float ZoneFit layer of the model it was quantised from."""

    def __init__(self, net: nn.Module, zonefit: nn.Module):
        super().__init__()
        self.net, self.zonefit = net, zonefit

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.zonefit(self.net(x), x[:, 6:8])


def quantize_int8(model: nn.Module, calibration: list[torch.Tensor], backend: str = "x86") -> nn.Module:
    """An int8 copy of ``model`` (eval mode) calibrated on ``calibration`` input batches (N x 8 x H x W)."""
    zonefit = getattr(model, "zonefit", None)
    if zonefit is not None:
        core = copy.deepcopy(model)
        core.zonefit = None
        return WithZoneFit(quantize_int8(core, calibration, backend), copy.deepcopy(zonefit)).eval()
    from torch.ao.quantization import get_default_qconfig_mapping
    from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx

    if not calibration:
        raise ValueError("quantisation needs at least one calibration batch")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torch.ao announces its move to torchao on every call
        torch.backends.quantized.engine = backend
        float_model = copy.deepcopy(model).cpu().eval()
        qconfig = get_default_qconfig_mapping(backend).set_module_name("head", None)
        for name in ("prior", "output"):  # the ToF prior and the residual output (model.py) stay float too
            qconfig = qconfig.set_module_name(name, None)
        prepared = prepare_fx(float_model, qconfig, example_inputs=(calibration[0],))
        with torch.no_grad():
            for x in calibration:
                prepared(x)
        return convert_fx(prepared)


def export(model: nn.Module, example: torch.Tensor, path: str | Path | None = None) -> bytes:
    """Trace ``model`` on ``example`` and serialise it as TorchScript; also write it to ``path`` if given."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with torch.no_grad():
            traced = torch.jit.trace(model.eval(), example)
        buf = io.BytesIO()
        torch.jit.save(traced, buf)
    data = buf.getvalue()
    if path is not None:
        tmp = Path(path).with_name(Path(path).name + ".tmp")
        tmp.write_bytes(data)
        tmp.replace(path)
    return data


def load_exported(source: str | Path | bytes) -> torch.jit.ScriptModule:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torch.jit.load(io.BytesIO(source) if isinstance(source, bytes) else str(source))


def float_size_bytes(model: nn.Module) -> int:
    """Size of the float32 state dict as saved by torch.save (the thesis's 'model size')."""
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    return len(buf.getvalue())
