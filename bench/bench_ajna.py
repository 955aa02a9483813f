"""Ajna inference on one CPU core at 320x240: latency of both sizes, float32 vs int8, parameters and FLOPs.

    python bench/bench_ajna.py                                    # untrained weights: latency, sizes, FLOPs
    python bench/bench_ajna.py --checkpoint RUN/model.pt --data DIR   # + calibration on DIR and float-vs-int8 EPE

Latency is the median of ``--repeats`` single-pair passes after two warm-up passes, with
``torch.set_num_threads(1)``; float and int8 passes alternate in the same process, so load from other
processes on a shared machine hits both alike, and the int8/float ratio is the figure to compare.
FLOPs come from ``torch.utils.flop_counter`` (2 per multiply-add). int8 = torch.ao FX static
quantisation (ajna/quantize.py) calibrated on ``--calibration`` pairs (random inputs without --data),
size = the exported TorchScript file. Thesis (ch. 2): 2.72 M parameters, 6.3 GFLOPs, 10.4 MB,
140.7 ms on an Intel i9, 49 ms on a Jetson TX2.
"""

from __future__ import annotations

import argparse
import io
import statistics
import tempfile
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from ajna.data import AjnaPairs
from ajna.model import CONFIGS, Ajna, flops, parameter_count
from ajna.predict import Predictor, export_torchscript
from ajna.quantize import int8
from ajna.train import load_model
from ajna.uncertainty import make_loss


def interleaved_ms(models: list, x: torch.Tensor, repeats: int) -> list[float]:
    times = [[] for _ in models]
    with torch.no_grad():
        for m in models:
            for _ in range(2):
                m(x)
        for _ in range(repeats):
            for k, m in enumerate(models):
                t = time.perf_counter()
                m(x)
                times[k].append(time.perf_counter() - t)
    return [1000 * statistics.median(t) for t in times]


def float_bytes(model) -> int:
    buf = io.BytesIO()
    torch.save(model.state_dict(), buf)
    return len(buf.getvalue())


def pad_to(x: torch.Tensor, multiple: int) -> torch.Tensor:
    h, w = x.shape[-2:]
    return F.pad(x, (0, (-w) % multiple, 0, (-h) % multiple), mode="replicate")


def epe(predictor, ds) -> float:
    tot, n = 0.0, 0
    for i in range(len(ds)):
        item = ds[i]
        flow, _, _ = predictor(item["input"][None])
        e = (flow[0] - item["flow"]).norm(dim=0)[item["valid"]]
        tot, n = tot + float(e.sum()), n + int(e.numel())
    return tot / max(n, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", help="trained model.pt (either size); others are benchmarked untrained")
    ap.add_argument("--data", help="dataset for calibration and the float-vs-int8 EPE")
    ap.add_argument("--max-pairs", type=int, default=16)
    ap.add_argument("--calibration", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()

    torch.set_num_threads(1)
    torch.manual_seed(0)
    x = torch.rand(1, 6, 240, 320)
    ds = AjnaPairs(args.data) if args.data else None
    trained = load_model(args.checkpoint)[0] if args.checkpoint else None
    print(f"torch {torch.__version__}, 1 thread, quantised engine {torch.backends.quantized.engine}, input 320x240")
    print(
        f"{'model':<8}{'params':>11}{'GFLOPs':>8}{'float MB':>10}{'int8 MB':>9}{'float ms':>10}{'int8 ms':>9}"
        f"{'int8/float':>11}"
    )
    for name, cfg in CONFIGS.items():
        model = trained if trained is not None and trained.config == cfg else Ajna(cfg)
        model.eval()
        if ds is not None:
            calib = [pad_to(ds[i]["input"][None], cfg.multiple) for i in range(min(args.calibration, len(ds)))]
        else:
            calib = [torch.rand(1, 6, 240, 320) for _ in range(args.calibration)]
        q = int8(model, calib)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "q.pt"
            export_torchscript(q, make_loss(), cfg.multiple, x, path)
            size = path.stat().st_size
            q_ts = Predictor.from_torchscript(path).model
        t_f, t_q = interleaved_ms([model, q_ts], x, args.repeats)
        print(
            f"{name:<8}{parameter_count(model):>11,}{flops(model) / 1e9:>8.2f}{float_bytes(model) / 1e6:>10.2f}"
            f"{size / 1e6:>9.2f}{t_f:>10.1f}{t_q:>9.1f}{t_q / t_f:>11.2f}"
        )
        if trained is not None and model is trained and ds is not None:
            sub = torch.utils.data.Subset(ds, list(range(min(args.max_pairs, len(ds)))))
            _, loss = load_model(args.checkpoint)
            f_epe = epe(Predictor(model, loss, cfg.multiple), sub)
            q_epe = epe(Predictor(q, loss, cfg.multiple), sub)
            print(
                f"  trained {name} on {args.data} ({len(sub)} pairs, valid pixels): EPE float {f_epe:.3f} px, "
                f"int8 {q_epe:.3f} px ({q_epe - f_epe:+.3f})"
            )
    print("thesis: Ajna 2.72 M parameters, 6.3 GFLOPs, 10.4 MB; 140.7 ms Intel i9 CPU, 49 ms Jetson TX2")


if __name__ == "__main__":
    main()
