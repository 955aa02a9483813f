"""int8 export: TinyDepth's torch.ao FX static post-training quantisation (``tinydepth.quantize``), reused.

int8 weights (per channel) and activations, calibrated on real pairs, x86 backend; the 3x3 ``head`` stays
float (TinyDepth's rule, which names the same module), so the flow in pixels and Υ keep their resolution.
:func:`ajna.predict.export_torchscript` saves the traced result with the loss preset inside, so
``ajna eval --torchscript`` and ``Predictor.from_torchscript`` read Υ correctly.
"""

from __future__ import annotations

import torch

from tinydepth.quantize import quantize_int8

from .model import Ajna


def int8(model: Ajna, calibration: list[torch.Tensor]) -> torch.nn.Module:
    """An int8 copy of ``model`` calibrated on N x 6 x H x W batches (H, W multiples of ``config.multiple``)."""
    bad = [
        tuple(x.shape)
        for x in calibration
        if x.shape[-1] % model.config.multiple or x.shape[-2] % model.config.multiple
    ]
    if bad:
        raise ValueError(f"calibration inputs {bad[:2]} are not multiples of {model.config.multiple}")
    return quantize_int8(model, calibration)
