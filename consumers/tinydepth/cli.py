"""The ``tinydepth`` command: ``train``, ``eval``, ``export``, ``predict``.

Errors (bad flags, files, datasets) print one line naming what is wrong and exit 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from worldgen.format import FormatError

from .augment import AugmentConfig
from .data import READINGS
from .losses import REGRESSION, LossConfig
from .model import CONFIGS


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tinydepth", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train on a WorldGen dataset with a ToF sensor")
    t.add_argument(
        "data",
        nargs="+",
        help="WorldGen dataset folder(s) (rgb, depth and tof modalities); several are trained on together",
    )
    t.add_argument("--out", required=True, help="run folder: config, checkpoints, logs")
    t.add_argument("--val", help="dataset folder evaluated after every epoch (no augmentation)")
    t.add_argument("--model", default="tinydepth", choices=sorted(CONFIGS))
    t.add_argument("--size", type=int, default=320, help="network input side in pixels (thesis: 320)")
    t.add_argument("--epochs", type=int, default=10)
    t.add_argument("--batch-size", type=int, default=8)
    t.add_argument("--lr", type=float, default=1e-3)
    t.add_argument("--weight-decay", type=float, default=0.01)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    t.add_argument("--max-pairs", type=int, help="use only the first N training pairs")
    t.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, cuda:1, ...")
    t.add_argument("--loss", default="l2", choices=REGRESSION, help="regression loss L_r")
    t.add_argument(
        "--weights",
        type=_floats,
        default=(0.8, 0.2, 0.2, 0.01),
        help="gamma_1..4 for L_r, L_SSIM, L_fb, L_edge (default 0.8,0.2,0.2,0.01)",
    )
    t.add_argument("--crop-min", type=float, default=0.6, help="smallest random crop, fraction of the image side")
    t.add_argument("--l5-sigmas", type=_floats, default=(0.4, 0.8, 1.2), help="ToF noise sigmas, metres")
    t.add_argument("--l5-noise-p", type=float, default=1.0, help="probability that a pair gets ToF noise")
    t.add_argument("--l5-drop-p", type=float, default=0.1, help="probability of no ToF signal at all")
    t.add_argument("--resume", action="store_true", help="continue the run in --out from last.pt")
    t.add_argument(
        "--no-tof-residual",
        action="store_true",
        help="plain sigmoid output instead of a correction of the ToF prior (model.py)",
    )
    t.add_argument(
        "--gate",
        action="store_true",
        help="a per-pixel confidence scales the correction of the ToF prior (model.py), starting near 0",
    )
    t.add_argument(
        "--zone-fit",
        type=float,
        default=0.0,
        metavar="KAPPA",
        help="end the model with the ZoneFit layer (model.py): each zone's level follows its ToF reading, "
        "trusted by kappa^2 / (kappa^2 + disagreement^2) in log depth (e.g. 0.15); 0: off",
    )
    t.add_argument(
        "--val-l5-noise",
        action="store_true",
        help="validate with the training ToF noise (fixed seed, like eval --l5-noise thesis)",
    )
    t.add_argument(
        "--reading-mix",
        type=_floats,
        help="curriculum: weights of the exact, realistic and thesis-augmented ToF reading per pair "
        "(e.g. 1,1,1; realistic needs datasets rendered with [sensors.realistic]); default: the "
        "stored reading, every pair thesis-augmented",
    )
    t.add_argument(
        "--trust-weight",
        type=float,
        default=0.0,
        help="weight of the prior-trust loss (no error beyond the ToF prior's; losses.trust_loss)",
    )
    t.add_argument(
        "--val-reading",
        choices=("stored",) + READINGS,
        default="stored",
        help="ToF reading of the per-epoch validation",
    )
    t.add_argument("--threads", type=int, help="torch CPU threads (default: torch's own)")
    t.add_argument(
        "--lr-schedule",
        choices=("constant", "cosine"),
        default="constant",
        help="cosine: the learning rate decays to 0 over --epochs (per epoch)",
    )

    e = sub.add_parser("eval", help="RMSE, REL, delta1-3 of a model and of the ToF alone on a dataset")
    e.add_argument("data", help="WorldGen dataset folder (held out; ideally another generator)")
    e.add_argument("--checkpoint", help="model.pt or last.pt from train (omit for the ToF baseline only)")
    e.add_argument("--torchscript", help="an exported (e.g. int8) TorchScript model instead of --checkpoint")
    e.add_argument("--size", type=int, default=320)
    e.add_argument("--batch-size", type=int, default=4)
    e.add_argument("--max-pairs", type=int, help="evaluate only the first N pairs")
    e.add_argument("--device", default="auto")
    e.add_argument("--json", help="also write the metrics to this file")
    e.add_argument("--label", default="tinydepth", help="row name for the model in the table")
    e.add_argument(
        "--l5-noise",
        choices=("none", "thesis", "realistic"),
        default="none",
        help="ToF reading model: none = the exact simulated reading; thesis = the exact reading with "
        "per-zone Gaussian noise, sigma from --l5-sigmas, no signal with p = --l5-drop-p (the same "
        "draw for the network's input and the L5 baseline); realistic = the realistic VL53L5CX "
        "model's reading (datasets rendered with [sensors.realistic])",
    )
    e.add_argument("--l5-sigmas", type=_floats, default=(0.4, 0.8, 1.2), help="ToF noise sigmas, metres")
    e.add_argument("--l5-drop-p", type=float, default=0.1, help="probability of no ToF signal for a pair")
    e.add_argument("--noise-seed", type=int, default=0, help="seed of the evaluation noise (reproducible)")

    x = sub.add_parser("export", help="int8 TorchScript of a checkpoint, calibrated on pairs of a dataset")
    x.add_argument("checkpoint", help="model.pt from train")
    x.add_argument("--data", required=True, help="dataset whose first --calibration pairs calibrate the int8 ranges")
    x.add_argument("--calibration", type=int, default=16)
    x.add_argument("--size", type=int, default=320)
    x.add_argument("--out", required=True, help="TorchScript file to write")

    r = sub.add_parser("predict", help="depth EXR + coloured PNG for two images and two 8x8 ToF readings")
    r.add_argument("image1")
    r.add_argument("image2")
    r.add_argument("tof1", help="8x8 metres: .npy, .txt or .csv")
    r.add_argument("tof2")
    r.add_argument("--checkpoint", help="model.pt or last.pt from train (default: the shipped tinydepth-s weights)")
    r.add_argument("--torchscript", help="an exported TorchScript model instead of --checkpoint")
    r.add_argument("--out", required=True, help="output prefix: writes OUT.exr and OUT.png")
    r.add_argument("--size", type=int, default=320)
    return p


def _load(args, device, optional: bool = False):
    from .quantize import load_exported
    from .train import load_model

    if args.checkpoint and args.torchscript:
        raise ValueError("give only one of --checkpoint and --torchscript")
    if not args.checkpoint and not args.torchscript:
        if optional:
            return None
        from .predict import default_checkpoint

        return load_model(default_checkpoint(), device)
    if args.torchscript:
        if not Path(args.torchscript).is_file():
            raise FileNotFoundError(f"{args.torchscript}: no such file")
        return load_exported(args.torchscript)  # quantised models run on the CPU
    return load_model(args.checkpoint, device)


def _train(args) -> None:
    from .train import TrainConfig, train

    if len(args.weights) != 4:
        raise ValueError(f"--weights: expected 4 numbers, got {len(args.weights)}")
    loss = LossConfig(args.loss, *args.weights, w_trust=args.trust_weight)
    aug = AugmentConfig(
        size=args.size,
        crop_min=args.crop_min,
        l5_sigmas=args.l5_sigmas,
        l5_noise_p=args.l5_noise_p,
        l5_drop_p=args.l5_drop_p,
    )
    data = args.data[0] if len(args.data) == 1 else list(args.data)
    cfg = TrainConfig(
        data=data,
        out=args.out,
        val_data=args.val,
        model=args.model,
        size=args.size,
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        weight_decay=args.weight_decay,
        seed=args.seed,
        workers=args.workers,
        max_pairs=args.max_pairs,
        device=args.device,
        loss=loss,
        augment=aug,
        tof_residual=not args.no_tof_residual,
        gate=args.gate,
        zone_fit=args.zone_fit,
        val_l5_noise=args.val_l5_noise,
        reading_mix=args.reading_mix,
        val_reading=args.val_reading,
        lr_schedule=args.lr_schedule,
    )
    if args.zone_fit < 0:
        raise ValueError(f"--zone-fit: kappa must be >= 0 (0: off), got {args.zone_fit}")
    if args.reading_mix is not None and len(args.reading_mix) != 3:
        raise ValueError(f"--reading-mix: expected 3 weights (exact, realistic, thesis), got {len(args.reading_mix)}")
    if args.threads is not None:
        if args.threads < 1:
            raise ValueError(f"--threads: must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    path = train(cfg, resume=args.resume)
    print(f"wrote {path}")


def _eval(args) -> None:
    from .data import TinyDepthPairs
    from .evaluate import THESIS_TABLE_5_1, evaluate, format_table
    from .train import pick_device

    device = pick_device(args.device)
    model = _load(args, device, optional=True)
    if args.torchscript:
        device = torch.device("cpu")
    noise = None
    if args.l5_noise == "thesis":
        if not 0.0 <= args.l5_drop_p <= 1.0 or any(x < 0 for x in args.l5_sigmas):
            raise ValueError("--l5-drop-p must be in [0, 1] and --l5-sigmas non-negative")
        noise = AugmentConfig(size=args.size, l5_sigmas=args.l5_sigmas, l5_drop_p=args.l5_drop_p)
    reading = {"none": "exact", "thesis": "thesis", "realistic": "realistic"}[args.l5_noise]
    ds = TinyDepthPairs(args.data, args.size, None, seed=args.noise_seed, noise_cfg=noise, reading=reading)
    if args.max_pairs:
        ds = torch.utils.data.Subset(ds, list(range(min(args.max_pairs, len(ds)))))
    results = evaluate(model, DataLoader(ds, batch_size=args.batch_size), device)
    if "tinydepth" in results:
        results = {args.label: results.pop("tinydepth"), **results}
    noise_text = {
        "none": "exact ToF",
        "realistic": "realistic L5 model",
        "thesis": f"ToF noise sigma in {list(args.l5_sigmas)} m, no signal p = {args.l5_drop_p}, "
        f"seed {args.noise_seed}",
    }[args.l5_noise]
    print(f"{args.data}: {len(ds)} pairs at {args.size}x{args.size}, {noise_text}")
    print(format_table(results, THESIS_TABLE_5_1))
    if args.json:
        l5_noise = (
            None
            if noise is None
            else {"sigmas": list(args.l5_sigmas), "drop_p": args.l5_drop_p, "seed": args.noise_seed}
        )
        Path(args.json).write_text(
            json.dumps(
                {
                    "data": args.data,
                    "pairs": len(ds),
                    "size": args.size,
                    "l5_noise": l5_noise,
                    "reading": reading,
                    "results": results,
                },
                indent=2,
            )
            + "\n"
        )


def _export(args) -> None:
    from .data import TinyDepthPairs
    from .quantize import export, quantize_int8
    from .train import load_model

    if args.calibration < 1:
        raise ValueError(f"--calibration: must be >= 1, got {args.calibration}")
    model = load_model(args.checkpoint).eval()
    ds = TinyDepthPairs(args.data, args.size, None)
    calib = [ds[i]["input"][None] for i in range(min(args.calibration, len(ds)))]
    data = export(quantize_int8(model, calib), calib[0], args.out)
    print(f"wrote {args.out} ({len(data) / 1e6:.2f} MB, calibrated on {len(calib)} pairs of {args.data})")


def _predict(args) -> None:
    from .predict import predict_files

    model = _load(args, torch.device("cpu"))
    exr, png = predict_files(model, args.image1, args.image2, args.tof1, args.tof2, args.out, args.size)
    print(f"wrote {exr} and {png}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        {"train": _train, "eval": _eval, "export": _export, "predict": _predict}[args.command](args)
    except (ValueError, FileNotFoundError, FormatError, FloatingPointError) as e:
        print(f"tinydepth {args.command}: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
