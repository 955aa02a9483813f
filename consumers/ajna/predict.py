"""Inference: a :class:`Predictor` (float checkpoint or exported TorchScript) and ``ajna predict``'s files.

``PREFIX.npz`` holds ``flow`` (H x W x 2 float32, pixels, u right / v down as ``flow_fw`` in docs/FORMAT.md)
and ``uncertainty`` (H x W x 2 float32: the standard deviation of each flow component in pixels, converted
from the raw Υ by the checkpoint's loss preset, :meth:`ajna.uncertainty.GeneralizedLoss.std`) plus
``upsilon`` (the raw Υ); ``PREFIX_flow.png`` is the colour wheel of :func:`worldgen.preview.flow_to_display`,
``PREFIX_uncertainty.png`` the ``plasma`` map of log(σ_u² + σ_v²)^½ between its 1st and 99th percentiles
(yellow: uncertain), as the thesis shows Υ.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import cv2
import numpy as np
import torch

from worldgen.format import atomic_write_bytes, png_bytes
from worldgen.preview import flow_to_display

from .data import stack_frames
from .model import predict_padded
from .uncertainty import GeneralizedLoss, make_loss

DEFAULT_CHECKPOINT = Path(__file__).parent / "weights" / "ajna_default.pt"
META_FILE = "ajna.json"  # the extra file of an exported TorchScript model: loss preset, lambda, size multiple


class Predictor:
    """Flow and uncertainty from N x 6 x H x W inputs of any size (padded to the network's multiple)."""

    def __init__(self, model: torch.nn.Module, loss: GeneralizedLoss, multiple: int, name: str = "ajna"):
        self.model, self.loss, self.multiple, self.name = model.eval(), loss, multiple, name

    @classmethod
    def from_checkpoint(cls, path: str | Path | None = None) -> Predictor:
        from .train import load_model

        path = Path(path) if path else DEFAULT_CHECKPOINT
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: no such checkpoint"
                + ("" if path != DEFAULT_CHECKPOINT else " (the shipped default is missing)")
            )
        model, loss = load_model(path)
        return cls(model, loss, model.config.multiple)

    @classmethod
    def from_torchscript(cls, path: str | Path) -> Predictor:
        if not Path(path).is_file():
            raise FileNotFoundError(f"{path}: no such file")
        extra = {META_FILE: ""}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = torch.jit.load(str(path), _extra_files=extra)
        if not extra[META_FILE]:
            raise ValueError(f"{path}: not an exported Ajna model (no {META_FILE} inside)")
        meta = json.loads(extra[META_FILE])
        return cls(model, make_loss(meta["loss"], meta["lam"]), meta["multiple"], name="ajna-torchscript")

    @torch.no_grad()
    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(flow, Υ, std), each N x 2 x H x W."""
        out = predict_padded(self.model, x.float(), self.multiple)
        return out[:, :2], out[:, 2:], self.loss.std(out[:, 2:])


def export_torchscript(
    model: torch.nn.Module, loss: GeneralizedLoss, multiple: int, example: torch.Tensor, path: str | Path
) -> None:
    """Trace ``model`` (float or int8) and save it with the loss preset inside, atomically."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with torch.no_grad():
            traced = torch.jit.trace(model.eval(), example)
        buf = io.BytesIO()
        meta = json.dumps({"loss": loss.name, "lam": loss.lam, "multiple": multiple})
        torch.jit.save(traced, buf, _extra_files={META_FILE: meta})
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)


def read_image(path: str | Path) -> torch.Tensor:
    """An 8/16-bit PNG/JPEG as 3 x H x W sRGB in [0, 1]."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"{path}: not a readable image")
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, -1)
    img = img[..., :3][..., ::-1]
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    return torch.from_numpy(np.ascontiguousarray(img).astype(np.float32) / scale).permute(2, 0, 1)


def uncertainty_to_display(std: np.ndarray) -> np.ndarray:
    """H x W x 2 standard deviations -> H x W x 3 uint8 RGB, plasma of the log vector deviation."""
    s = np.log(np.sqrt((std.astype(np.float64) ** 2).sum(-1)) + 1e-6)
    lo, hi = np.percentile(s, [1, 99])
    norm = np.clip((s - lo) / max(hi - lo, 1e-6), 0, 1)
    return cv2.applyColorMap((norm * 255).astype(np.uint8), cv2.COLORMAP_PLASMA)[..., ::-1]


def predict_files(predictor: Predictor, image1, image2, prefix) -> list[Path]:
    """Run on two image files; write PREFIX.npz, PREFIX_flow.png, PREFIX_uncertainty.png (all or none)."""
    a, b = read_image(image1), read_image(image2)
    if a.shape != b.shape:
        raise ValueError(f"{image2}: size {tuple(b.shape[1:])} differs from {image1}'s {tuple(a.shape[1:])}")
    flow, ups, std = (t[0].permute(1, 2, 0).numpy() for t in predictor(stack_frames(a, b)[None]))
    prefix = Path(prefix)
    if not prefix.parent.is_dir():
        raise FileNotFoundError(f"{prefix.parent}: no such folder for --out")
    buf = io.BytesIO()
    np.savez_compressed(
        buf, flow=flow.astype(np.float32), uncertainty=std.astype(np.float32), upsilon=ups.astype(np.float32)
    )
    files = {
        prefix.with_name(prefix.name + ".npz"): buf.getvalue(),
        prefix.with_name(prefix.name + "_flow.png"): png_bytes(flow_to_display(flow)),
        prefix.with_name(prefix.name + "_uncertainty.png"): png_bytes(uncertainty_to_display(std)),
    }
    for path, data in files.items():  # everything is encoded before the first byte is written
        atomic_write_bytes(path, data)
    return list(files)
