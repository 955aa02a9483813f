"""Training loop: the thesis's schedule shape (Adam at ``lr``, then a phase at ``lr / 10``), sized for a CPU.

Determinism: the pair order comes from a ``torch.Generator`` seeded with (seed, epoch), the augmentation
from ``default_rng([seed, epoch, index])`` (:mod:`ajna.data`), the initial weights from ``seed``; weights and
optimiser state are checkpointed after every epoch, so a run stopped after any epoch and resumed gives the
same weights as an uninterrupted one (same device and thread count; tests/test_ajna_train.py). The run
folder, its checkpoint and the resume checks are :mod:`trainkit.checkpoints`'s, as tinydepth's.

The run folder holds ``config.json``, ``last.pt`` (model, optimiser, epoch), ``model.pt`` (weights, model
config and loss preset: what ``eval``/``predict``/``apply`` load), ``log.csv`` and ``log.json`` (one row per
epoch: mean training loss parts, validation loss and EPE, learning rate, seconds).

BatchNorm statistics (``bn_pass``): in training mode BN keeps an exponential average (momentum 0.1) of the
last few dozen batches' statistics, and the pooled sets differ a lot (piles with flows of several pixels, task
scenes with sub-pixel ones, static pairs), so model.pt's statistics depend on which sets the last batches
drew. With ``bn_pass`` they are recomputed after the last epoch as the exact mean over one more augmented pass
of all training pairs (``torch.optim.swa_utils.update_bn``); ``last.pt`` keeps the running ones, so resuming
is unchanged, and the log's last row gains ``val_epe_bn`` (the validation EPE with the recomputed statistics).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch.optim.swa_utils import update_bn
from torch.utils.data import DataLoader
from trainkit import deterministic
from trainkit.checkpoints import save_checkpoint, start_run, write_logs

from .data import AjnaPairs
from .model import CONFIGS, Ajna, ModelConfig, parameter_count, predict_padded
from .uncertainty import DEFAULT, GeneralizedLoss, make_loss

# settings that must match for --resume to continue the same run; epochs and lr_drop_epoch may change
# (lengthen or shorten a run): the continued epochs follow the new schedule, which lr_at reads per epoch
RESUME_KEYS = (
    "data",
    "model",
    "crop",
    "seed",
    "batch_size",
    "max_pairs",
    "loss",
    "lam",
    "lr",
    "static_pairs",
    "target",
    "init",
    "occluded_weight",
)


@dataclass
class TrainConfig:
    data: str | list[str]  # one dataset folder, or several (their pairs are pooled)
    out: str
    val_data: str | None = None
    model: str = "ajna"
    crop: tuple[int, int] | None = None  # random crop (W, H); None: whole images
    epochs: int = 10
    lr_drop_epoch: int | None = None  # first epoch of the low-rate phase (lr / 10); None: no drop
    batch_size: int = 8
    lr: float = 1e-4
    seed: int = 0
    max_pairs: int | None = None
    loss: str = DEFAULT
    lam: float | None = None
    threads: int | None = None  # torch.set_num_threads; None leaves torch's default
    static_pairs: float = 0.0  # share of training items made static pairs (zero flow; ajna.data.augment)
    bn_pass: bool = False  # model.pt's BatchNorm statistics: one exact average over the training pairs (below)
    target: str = "valid"  # the label: "valid" flow_fw pixels only, "full" also occluded ones (ajna.data, TARGETS)
    occluded_weight: float = 1.0  # target full: the loss weight of the pixels flow_fw_valid drops (ajna.data)
    init: str | None = None  # model.pt whose weights start the run (a second stage); None: random from seed

    def to_dict(self) -> dict:
        d = asdict(self)
        d["crop"] = None if self.crop is None else list(self.crop)
        return d


def lr_at(cfg: TrainConfig, epoch: int) -> float:
    return cfg.lr * (0.1 if cfg.lr_drop_epoch is not None and epoch >= cfg.lr_drop_epoch else 1.0)


def save_model(path: Path, model: Ajna, loss: GeneralizedLoss, extra: dict | None = None) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(
        {
            "model_config": model.config.to_dict(),
            "loss": loss.name,
            "lam": loss.lam,
            "state_dict": model.state_dict(),
            **(extra or {}),
        },
        tmp,
    )
    tmp.replace(path)


def load_model(path: str | Path, device: torch.device | str = "cpu") -> tuple[Ajna, GeneralizedLoss]:
    """The model and its loss preset (which says what Υ means) from ``model.pt`` or ``last.pt``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    ck = torch.load(path, map_location=device, weights_only=False)
    if not isinstance(ck, dict) or "model_config" not in ck or "loss" not in ck:
        raise ValueError(f"{path}: not an Ajna checkpoint (no model_config/loss)")
    cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in ck["model_config"].items()}
    model = Ajna(ModelConfig(**cfg))
    model.load_state_dict(ck["state_dict"])
    return model.to(device).eval(), make_loss(ck["loss"], ck["lam"])


@torch.no_grad()
def validate(model: Ajna, loader: DataLoader, loss: GeneralizedLoss) -> dict[str, float]:
    """Loss and EPE over the valid pixels of a dataset, pixel-weighted."""
    model.eval()
    tot = {"loss": 0.0, "epe": 0.0}
    n = 0.0
    for batch in loader:
        out = predict_padded(model, batch["input"], model.config.multiple)
        value, parts = loss(out[:, :2], batch["flow"], out[:, 2:], batch["valid"])
        k = float(batch["valid"].sum())
        tot["loss"] += parts["total"] * k
        tot["epe"] += parts["epe"] * k
        n += k
    return {k: v / max(n, 1.0) for k, v in tot.items()}


def train(cfg: TrainConfig, resume: bool = False, log=print) -> Path:
    """Train per ``cfg``; with ``resume`` continue from ``out/last.pt``. Returns the path of model.pt."""
    if cfg.model not in CONFIGS:
        raise ValueError(f"model: unknown {cfg.model!r} (choose from {sorted(CONFIGS)})")
    if cfg.epochs < 1 or cfg.batch_size < 1 or not cfg.lr > 0:
        raise ValueError("epochs and batch_size must be >= 1 and lr > 0")
    with deterministic("cpu", threads=cfg.threads):  # process-wide switches, for this run only
        return _train(cfg, resume, log)


def _train(cfg: TrainConfig, resume: bool, log) -> Path:
    loss = make_loss(cfg.loss, cfg.lam)
    out = Path(cfg.out)
    train_set = _training_pairs(cfg)
    indices = list(range(len(train_set)))[: cfg.max_pairs] if cfg.max_pairs else list(range(len(train_set)))
    subset = torch.utils.data.Subset(train_set, indices)
    val_loader = DataLoader(AjnaPairs(cfg.val_data), batch_size=cfg.batch_size) if cfg.val_data else None

    torch.manual_seed(cfg.seed)
    model = Ajna(CONFIGS[cfg.model])
    if cfg.init:
        _init_from(model, cfg.init, loss)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    defaults = TrainConfig(data="", out="").to_dict()  # the values of keys a run's config.json predates
    start_epoch, history = start_run(out, cfg.to_dict(), RESUME_KEYS, model, opt, resume, defaults, log=log)
    log(
        f"{cfg.model}: {parameter_count(model):,} parameters, loss {loss.name} (lambda {loss.lam}); "
        f"{len(subset)} training pairs ({cfg.target} target), crop {cfg.crop}, {torch.get_num_threads()} threads"
    )

    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        for group in opt.param_groups:
            group["lr"] = lr_at(cfg, epoch)
        train_set.set_epoch(epoch)
        order = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
        loader = DataLoader(
            subset,
            batch_size=cfg.batch_size,
            shuffle=True,
            generator=order,
            drop_last=len(subset) >= 2 * cfg.batch_size,
        )
        model.train()
        rows = []
        for batch in loader:
            pred = predict_padded(model, batch["input"], model.config.multiple)
            value, parts = loss(pred[:, :2], batch["flow"], pred[:, 2:], batch["valid"])
            if not math.isfinite(parts["total"]):
                raise FloatingPointError(f"epoch {epoch}: non-finite loss {parts}")
            opt.zero_grad(set_to_none=True)
            value.backward()
            opt.step()
            rows.append(parts)
        row = {"epoch": epoch, "lr": lr_at(cfg, epoch)}
        row |= {f"train_{k}": sum(r[k] for r in rows) / len(rows) for k in rows[0]}
        if val_loader is not None:
            row |= {f"val_{k}": v for k, v in validate(model, val_loader, loss).items()}
        row["seconds"] = time.perf_counter() - t0
        history.append(row)
        save_checkpoint(
            out, model, opt, epoch, {"model_config": model.config.to_dict(), "loss": loss.name, "lam": loss.lam}
        )
        write_logs(out, history)
        log(" ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    if cfg.bn_pass:
        recompute_bn(model, train_set, subset, cfg)
        if val_loader is not None:
            history[-1]["val_epe_bn"] = validate(model, val_loader, loss)["epe"]
            write_logs(out, history)
            log(f"BatchNorm statistics recomputed over {len(subset)} pairs: val_epe {history[-1]['val_epe_bn']:.4g}")
    save_model(out / "model.pt", model, loss, {"train_config": cfg.to_dict()})
    return out / "model.pt"


def _init_from(model: Ajna, path: str, loss: GeneralizedLoss) -> None:
    """Start from the weights of an earlier run's model.pt (same architecture and loss preset, since Υ's meaning
    must not change between the stages); the optimiser starts fresh."""
    start, start_loss = load_model(path)
    if start.config != model.config:
        raise ValueError(f"init: {path} is a {start.config.to_dict()} model, not this run's {model.config.to_dict()}")
    if (start_loss.name, start_loss.lam) != (loss.name, loss.lam):
        raise ValueError(
            f"init: {path} was trained with loss {start_loss.name} (lambda {start_loss.lam}), "
            f"this run uses {loss.name} (lambda {loss.lam})"
        )
    model.load_state_dict(start.state_dict())


def recompute_bn(model: Ajna, train_set, subset, cfg: TrainConfig) -> None:
    """The exact mean BatchNorm statistics over one augmented pass of the training pairs (module docstring),
    drawn as epoch ``cfg.epochs`` would be."""
    train_set.set_epoch(cfg.epochs)
    order = torch.Generator().manual_seed(cfg.seed * 100_003 + cfg.epochs)
    loader = DataLoader(subset, batch_size=cfg.batch_size, shuffle=True, generator=order)
    m = model.config.multiple

    def inputs():
        for batch in loader:
            x = batch["input"]
            yield F.pad(x, (0, (-x.shape[-1]) % m, 0, (-x.shape[-2]) % m), mode="replicate")

    update_bn(inputs(), model)
    model.eval()


class _Pooled(torch.utils.data.ConcatDataset):
    """Several datasets' training pairs as one; ``set_epoch`` reaches each."""

    def set_epoch(self, epoch: int) -> None:
        for d in self.datasets:
            d.set_epoch(epoch)


def _training_pairs(cfg: TrainConfig) -> AjnaPairs | _Pooled:
    """The augmented pairs of ``cfg.data``; dataset k draws its augmentation from seed + 7919 k (k = 0 keeps a
    single dataset's draws), and without a crop every dataset must have the first one's resolution."""

    def pairs(root: str, k: int) -> AjnaPairs:
        return AjnaPairs(
            root,
            augment=True,
            crop=cfg.crop,
            seed=cfg.seed + 7919 * k,
            static=cfg.static_pairs,
            target=cfg.target,
            occluded_weight=cfg.occluded_weight,
        )

    if isinstance(cfg.data, str):
        return pairs(cfg.data, 0)
    if not cfg.data:
        raise ValueError("data: no training dataset given")
    sets = [pairs(root, k) for k, root in enumerate(cfg.data)]
    if cfg.crop is None:
        sizes = [tuple(d.pairs[0]["frame0"]["flow_fw_valid"].shape[-2:]) for d in sets]
        for root, size in zip(cfg.data, sizes):
            if size != sizes[0]:
                raise ValueError(
                    f"{root}: images are {size[1]}x{size[0]}, {cfg.data[0]}'s {sizes[0][1]}x{sizes[0][0]}; "
                    "pass --crop to train on datasets of different sizes"
                )
    return _Pooled(sets)
