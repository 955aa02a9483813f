"""The ``ajna`` command: ``train``, ``eval``, ``plot``, ``predict``, ``apply``, ``export``.

Errors (bad flags, files, datasets) print one line naming what is wrong and exit 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from worldgen.format import FormatError, atomic_write_bytes

from .data import TARGETS
from .model import CONFIGS
from .uncertainty import DEFAULT, PRESETS


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected W,H, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"expected positive W,H, got {text!r}")
    return w, h


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ajna", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train on the forward flow of a WorldGen dataset")
    t.add_argument(
        "data",
        nargs="+",
        help="WorldGen dataset folder(s) with rgb, flow_fw (and its flow_fw_valid); several are pooled",
    )
    t.add_argument("--out", required=True, help="run folder: config, checkpoints, logs")
    t.add_argument("--val", help="dataset folder evaluated after every epoch (no augmentation)")
    t.add_argument("--model", default="ajna", choices=sorted(CONFIGS))
    t.add_argument("--crop", type=_size, help="random training crop W,H (default: whole images)")
    t.add_argument("--epochs", type=int, default=10)
    t.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate of the first phase (thesis: 1e-4)")
    t.add_argument("--lr-drop-epoch", type=int, help="first epoch of the second phase at lr / 10")
    t.add_argument("--batch-size", type=int, default=8)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--max-pairs", type=int, help="use only the first N training pairs")
    t.add_argument("--loss", default=DEFAULT, choices=sorted(PRESETS), help="uncertainty loss preset (Table 2.1)")
    t.add_argument("--lam", type=float, help="lambda of the preset (default: the table's)")
    t.add_argument("--threads", type=int, help="torch.set_num_threads (the recipe uses 1)")
    t.add_argument(
        "--static-pairs", type=float, default=0.0, help="share of training items made static pairs (zero flow)"
    )
    t.add_argument(
        "--target",
        choices=TARGETS,
        default="valid",
        help="label: valid = flow_fw where flow_fw_valid only; full = also occluded and out-of-view pixels, "
        "by the reprojected flow (needs depth and instance)",
    )
    t.add_argument(
        "--occluded-weight",
        type=float,
        default=1.0,
        help="with --target full: loss weight of the pixels flow_fw_valid drops (default 1)",
    )
    t.add_argument("--init", help="model.pt of an earlier run to start from (a second stage, e.g. --target full)")
    t.add_argument(
        "--bn-pass", action="store_true", help="recompute model.pt's BatchNorm statistics over the training pairs"
    )
    t.add_argument("--resume", action="store_true", help="continue the run in --out from last.pt")

    e = sub.add_parser("eval", help="EPE, Fl-all, uncertainty quality and the OpenCV baselines on a dataset")
    e.add_argument("data", help="WorldGen dataset folder (held out; ideally another generator too)")
    e.add_argument("--checkpoint", help="model.pt from train (default: the shipped checkpoint)")
    e.add_argument("--torchscript", help="an exported (e.g. int8) TorchScript model instead of --checkpoint")
    e.add_argument("--no-baselines", action="store_true", help="skip OpenCV DIS and Farneback")
    e.add_argument("--max-pairs", type=int, help="evaluate only the first N pairs")
    e.add_argument("--threads", type=int)
    e.add_argument("--json", help="also write the metrics (with the sparsification curves) to this file")
    e.add_argument("--plot", help="also draw the sparsification curves and their oracles into this PNG")

    g = sub.add_parser("plot", help="the sparsification PNG of a saved ajna eval --json, without recomputing")
    g.add_argument("results", help="JSON written by ajna eval --json")
    g.add_argument("--out", required=True, help="PNG to write")

    r = sub.add_parser(
        "predict", help="flow + uncertainty of two images: PREFIX.npz, PREFIX_flow.png, PREFIX_uncertainty.png"
    )
    r.add_argument("image1")
    r.add_argument("image2")
    r.add_argument("--out", required=True, help="output prefix")
    r.add_argument("--checkpoint", help="model.pt from train (default: the shipped checkpoint)")

    a = sub.add_parser("apply", help="score an uncertainty-driven application on a WorldGen task dataset")
    a.add_argument("task", choices=("dodge", "navigate", "gap", "pile"))
    a.add_argument("data", help="WorldGen dataset folder (the task generator's scenes; pile: any pile dataset)")
    a.add_argument("--checkpoint", help="model.pt from train (default: the shipped checkpoint)")
    a.add_argument("--no-baselines", action="store_true", help="skip the OpenCV and ground-truth rows")
    a.add_argument("--max-scenes", type=int)
    a.add_argument("--json", help="also write the table to this file")

    x = sub.add_parser(
        "export", help="int8 TorchScript of a checkpoint, calibrated on a dataset (for eval --torchscript)"
    )
    x.add_argument("data", help="WorldGen dataset folder whose first pairs calibrate the int8 ranges")
    x.add_argument("--out", required=True, help="TorchScript file to write")
    x.add_argument("--checkpoint", help="model.pt from train (default: the shipped checkpoint)")
    x.add_argument("--calibration", type=int, default=8, help="number of calibration pairs")
    return p


def _export(args) -> None:
    import torch.nn.functional as F

    from .data import AjnaPairs
    from .predict import Predictor, export_torchscript
    from .quantize import int8

    p = Predictor.from_checkpoint(args.checkpoint)
    ds = AjnaPairs(args.data)
    m = p.multiple

    def padded(x):
        return F.pad(x[None], (0, (-x.shape[-1]) % m, 0, (-x.shape[-2]) % m), mode="replicate")

    calib = [padded(ds[i]["input"]) for i in range(min(args.calibration, len(ds)))]
    export_torchscript(int8(p.model, calib), p.loss, m, calib[0], args.out)
    print(f"wrote {args.out} (int8, calibrated on {len(calib)} pairs of {args.data})")


def _train(args) -> None:
    from .train import TrainConfig, train

    cfg = TrainConfig(
        data=args.data[0] if len(args.data) == 1 else args.data,
        out=args.out,
        val_data=args.val,
        model=args.model,
        crop=args.crop,
        epochs=args.epochs,
        lr_drop_epoch=args.lr_drop_epoch,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        max_pairs=args.max_pairs,
        loss=args.loss,
        lam=args.lam,
        threads=args.threads,
        static_pairs=args.static_pairs,
        bn_pass=args.bn_pass,
        target=args.target,
        init=args.init,
        occluded_weight=args.occluded_weight,
    )
    print(f"wrote {train(cfg, resume=args.resume)}")


def _predictor(args):
    """A :class:`ajna.predict.Predictor` from --checkpoint / --torchscript, else the shipped checkpoint."""
    from .predict import Predictor

    torchscript = getattr(args, "torchscript", None)
    if args.checkpoint and torchscript:
        raise ValueError("give only one of --checkpoint and --torchscript")
    if torchscript:
        return Predictor.from_torchscript(torchscript)
    return Predictor.from_checkpoint(args.checkpoint)


def _eval(args) -> None:
    import torch

    from .evaluate import evaluate_dataset, format_table
    from .plot import draw_sparsification

    for flag, path in (("--json", args.json), ("--plot", args.plot)):
        _check_folder(flag, path)  # before the evaluation, not after it
    if args.threads:
        torch.set_num_threads(args.threads)
    results = evaluate_dataset(args.data, _predictor(args), baselines=not args.no_baselines, max_pairs=args.max_pairs)
    print(format_table(results))
    files = {}  # everything is encoded before the first byte is written
    if args.json:
        files[args.json] = (json.dumps(results, indent=2) + "\n").encode()
    if args.plot:
        files[args.plot] = draw_sparsification(results)
    for path, data in files.items():
        atomic_write_bytes(Path(path), data)


def _plot(args) -> None:
    from .plot import draw_sparsification, load_results

    _check_folder("--out", args.out)
    png = draw_sparsification(load_results(args.results))
    atomic_write_bytes(Path(args.out), png)
    print(f"wrote {args.out}")


def _check_folder(flag: str, path: str | None) -> None:
    if path and not Path(path).resolve().parent.is_dir():
        raise FileNotFoundError(f"{Path(path).parent}: no such folder for {flag}")


def _predict(args) -> None:
    from .predict import predict_files

    paths = predict_files(_predictor(args), args.image1, args.image2, args.out)
    print("wrote " + ", ".join(str(p) for p in paths))


def _apply(args) -> None:
    from .apply import format_apply_table, run_task

    table = run_task(
        args.task, args.data, _predictor(args), baselines=not args.no_baselines, max_scenes=args.max_scenes
    )
    print(format_apply_table(args.task, table))
    if args.json:
        Path(args.json).write_text(json.dumps(table, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        commands = {
            "train": _train,
            "eval": _eval,
            "plot": _plot,
            "predict": _predict,
            "apply": _apply,
            "export": _export,
        }
        commands[args.command](args)
    except (ValueError, FileNotFoundError, FormatError, FloatingPointError) as e:
        print(f"ajna {args.command}: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
