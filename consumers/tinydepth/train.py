"""Training loop: AdamW, per-epoch checkpoints with resume, CSV + JSON logs, deterministic seeds.

Determinism: every random draw is a function of (seed, epoch, index) -- the pair order comes from a
``torch.Generator`` seeded with (seed, epoch), the augmentation from numpy's
``default_rng([seed, epoch, index])`` -- and the weights and optimiser state are checkpointed at
the end of every epoch, so a run stopped after any epoch and resumed gives the same weights as an
uninterrupted one (on the same device and thread count). The process-wide switches this needs
(deterministic kernels, the global RNG) hold only while :func:`train` runs (:func:`trainkit.deterministic`).

The output folder holds ``config.json`` (the run's settings), ``last.pt`` (model, optimiser, epoch),
``model.pt`` (weights + model config only, what ``eval``/``predict`` load), ``log.csv`` and
``log.json`` (one row per epoch: mean training losses, validation metrics, seconds).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch
from torch.utils.data import DataLoader
from trainkit import deterministic
from trainkit.checkpoints import save_checkpoint, start_run, write_logs

from .augment import AugmentConfig
from .data import TinyDepthPairs
from .evaluate import evaluate
from .losses import LossConfig, total_loss
from .model import CONFIGS, ModelConfig, TinyDepth, swap_views

# settings that must match for --resume to continue the same run (epochs and the schedule may change), and the
# value of those added later in runs saved before them
RESUME_KEYS = (
    "data",
    "model",
    "size",
    "seed",
    "batch_size",
    "max_pairs",
    "tof_residual",
    "gate",
    "zone_fit",
    "reading_mix",
)
RESUME_DEFAULTS = {"tof_residual": False, "gate": False, "zone_fit": 0.0}


@dataclass
class TrainConfig:
    data: str | list[str]  # one dataset folder, or several trained on together (a mix)
    out: str
    val_data: str | None = None
    model: str = "tinydepth"
    size: int = 320
    epochs: int = 10
    batch_size: int = 8
    lr: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.01
    seed: int = 0
    workers: int = 0
    max_pairs: int | None = None  # use only the first N pairs of the training set (small runs)
    device: str = "auto"
    loss: LossConfig = field(default_factory=LossConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    tof_residual: bool = True  # the model corrects the ToF prior (model.py); False: plain sigmoid output
    gate: bool = False  # a per-pixel confidence scales that correction (model.ModelConfig.gate)
    zone_fit: float = 0.0  # > 0: the ZoneFit output layer with this kappa (model.ZoneFit); 0: off
    val_l5_noise: bool = False  # validation ToF with the training noise model, fixed seed
    # curriculum of ToF reading models: weights of (exact, realistic, thesis) per training pair (data.READINGS);
    # None: the dataset's stored reading with the thesis augmentation on every pair (the original recipe)
    reading_mix: tuple[float, float, float] | None = None
    val_reading: str = "stored"  # the ToF reading validation sees (data.READINGS or "stored")
    lr_schedule: str = "constant"  # or "cosine": lr * (1 + cos(pi * epoch / epochs)) / 2, set per epoch

    def to_dict(self) -> dict:
        d = asdict(self)
        d["betas"] = list(self.betas)
        if d["reading_mix"] is not None:
            d["reading_mix"] = list(self.reading_mix)
        return d


def training_set(cfg: TrainConfig) -> torch.utils.data.Dataset:
    """The pairs of ``cfg.data``: one :class:`TinyDepthPairs`, or their concatenation for several folders
    (each with its own augmentation stream)."""
    roots = [cfg.data] if isinstance(cfg.data, str) else list(cfg.data)
    if not roots:
        raise ValueError("data: no training dataset given")
    sets = [
        TinyDepthPairs(
            root,
            cfg.size,
            cfg.augment,
            cfg.seed,
            max_depth=cfg.augment.max_depth,
            reading_mix=cfg.reading_mix,
            stream=k,
        )
        for k, root in enumerate(roots)
    ]
    return sets[0] if len(sets) == 1 else _Mix(sets)


class _Mix(torch.utils.data.ConcatDataset):
    def set_epoch(self, epoch: int) -> None:
        for d in self.datasets:
            d.set_epoch(epoch)


def epoch_lr(cfg: TrainConfig, epoch: int) -> float:
    """The learning rate of ``epoch``: a function of the epoch alone, so a resumed run follows the same curve."""
    if cfg.lr_schedule == "constant":
        return cfg.lr
    if cfg.lr_schedule == "cosine":
        return cfg.lr * 0.5 * (1.0 + math.cos(math.pi * epoch / max(cfg.epochs, 1)))
    raise ValueError(f"lr_schedule: {cfg.lr_schedule!r} is not 'constant' or 'cosine'")


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def save_model(path: Path, model: TinyDepth, extra: dict | None = None) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"model_config": model.config.to_dict(), "state_dict": model.state_dict(), **(extra or {})}, tmp)
    tmp.replace(path)


def load_model(path: str | Path, device: torch.device | str = "cpu") -> TinyDepth:
    """A model saved by :func:`save_model` (``model.pt``) or a training checkpoint (``last.pt``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    ck = torch.load(path, map_location=device, weights_only=False)
    if "model_config" not in ck:
        raise ValueError(f"{path}: not a TinyDepth checkpoint (no model_config)")
    cfg = ck["model_config"]
    model = TinyDepth(ModelConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}))
    model.load_state_dict(ck["state_dict"])
    return model.to(device)


def _collate_epoch_means(rows: list[dict[str, float]]) -> dict[str, float]:
    keys = rows[0].keys()
    return {k: sum(r[k] for r in rows) / len(rows) for k in keys}


def train(cfg: TrainConfig, resume: bool = False, log=print) -> Path:
    """Train per ``cfg``; with ``resume`` continue from ``out/last.pt``. Returns the path of model.pt."""
    if cfg.model not in CONFIGS:
        raise ValueError(f"model: unknown {cfg.model!r} (choose from {sorted(CONFIGS)})")
    if cfg.zone_fit < 0:
        raise ValueError(f"zone_fit: kappa must be >= 0 (0: off), got {cfg.zone_fit}")
    epoch_lr(cfg, 0)  # a bad schedule name fails before anything is written
    device = pick_device(cfg.device)
    with deterministic(device):
        return _train(cfg, resume, log, device)


def _train(cfg: TrainConfig, resume: bool, log, device: torch.device) -> Path:
    out = Path(cfg.out)
    multiple = 2 ** (len(CONFIGS[cfg.model].blocks) + 1)
    if cfg.size % multiple:
        raise ValueError(f"size: {cfg.size} is not a multiple of {multiple} (needed by {cfg.model})")

    train_set = training_set(cfg)
    indices = list(range(len(train_set)))[: cfg.max_pairs] if cfg.max_pairs else list(range(len(train_set)))
    subset = torch.utils.data.Subset(train_set, indices)
    val_loader = None
    if cfg.val_data:
        val_set = TinyDepthPairs(
            cfg.val_data,
            cfg.size,
            None,
            cfg.seed,
            max_depth=cfg.augment.max_depth,
            noise_cfg=cfg.augment if cfg.val_l5_noise or cfg.val_reading == "thesis" else None,
            reading=cfg.val_reading,
        )
        val_loader = DataLoader(val_set, batch_size=cfg.batch_size, num_workers=cfg.workers)

    torch.manual_seed(cfg.seed)
    model_cfg = replace(CONFIGS[cfg.model], tof_residual=cfg.tof_residual, gate=cfg.gate, zone_fit=cfg.zone_fit)
    model = TinyDepth(model_cfg).to(device)  # weights from the seed
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
    start_epoch, history = start_run(
        out, cfg.to_dict(), RESUME_KEYS, model, opt, resume, RESUME_DEFAULTS, map_location=device, log=log
    )
    log(
        f"{cfg.model}: {sum(p.numel() for p in model.parameters()):,} parameters on {device}; "
        f"{len(subset)} training pairs at {cfg.size}x{cfg.size}"
    )

    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        train_set.set_epoch(epoch)
        torch.manual_seed(cfg.seed * 100_003 + epoch)
        order = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
        loader = DataLoader(
            subset,
            batch_size=cfg.batch_size,
            shuffle=True,
            generator=order,
            num_workers=cfg.workers,
            drop_last=len(subset) >= 2 * cfg.batch_size,
        )
        model.train()
        for group in opt.param_groups:
            group["lr"] = epoch_lr(cfg, epoch)
        rows = []
        for batch in loader:
            batch = {k: v.to(device) for k, v in batch.items()}
            x = batch["input"]
            pred, raw = model.depths(x, batch["zones"])  # the crop's zone map (ZoneFit); both views share it
            swapped = model(swap_views(x), batch["zones"]) if cfg.loss.w_fb else None
            loss, parts = total_loss(pred, swapped, batch, cfg.loss)
            if model.zonefit is not None:  # the network's own depth too: zones the layer pins teach it nothing
                raw_loss, raw_parts = total_loss(raw, None, batch, replace(cfg.loss, w_fb=0.0))
                loss = loss + raw_loss
                parts |= {"raw": raw_parts["total"], "total": float(loss.detach())}
            if not math.isfinite(parts["total"]):
                raise FloatingPointError(f"epoch {epoch}: non-finite loss {parts}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            rows.append(parts)
        row = {"epoch": epoch} | {f"train_{k}": v for k, v in _collate_epoch_means(rows).items()}
        if val_loader is not None:
            metrics = evaluate(model, val_loader, device, cfg.augment.max_depth, baseline=epoch == start_epoch)
            row |= {f"val_{k}": v for k, v in metrics["tinydepth"].items() if k != "pixels"}
            if "l5_smooth" in metrics:
                log("val l5 baseline: " + ", ".join(f"{k} {v:.4g}" for k, v in metrics["l5_smooth"].items()))
        row["seconds"] = time.perf_counter() - t0
        history.append(row)
        save_checkpoint(out, model, opt, epoch, {"model_config": model.config.to_dict()})
        write_logs(out, history)
        log(" ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    save_model(out / "model.pt", model, {"train_config": cfg.to_dict()})
    return out / "model.pt"
