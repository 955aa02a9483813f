"""TinyDepth inference on one CPU core: latency per pair at 320x320 for both sizes, float32 vs int8.

    python bench/bench_tinydepth.py                                  # untrained weights: latency and sizes
    python bench/bench_tinydepth.py --checkpoint-s RUN/model.pt --data DIR --size 128
                                                                     # + metrics of float vs int8 on DIR

Latency is the median of ``--repeats`` single-pair forward passes after two warm-up passes, with
``torch.set_num_threads(1)`` (the thesis's single-core Raspberry Pi setting); the int8/float ratio
is measured in the same process. The int8 model is torch.ao FX static post-training quantisation
(see tinydepth/quantize.py), calibrated on ``--calibration`` pairs of DIR (random inputs without
DIR), exported with TorchScript; its size is the exported file's.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch.utils.data import DataLoader, Subset

from tinydepth.data import TinyDepthPairs
from tinydepth.evaluate import evaluate
from tinydepth.model import build, count_parameters
from tinydepth.quantize import export, float_size_bytes, load_exported, quantize_int8
from tinydepth.train import load_model


def latency_ms(model, x: torch.Tensor, repeats: int) -> float:
    with torch.no_grad():
        for _ in range(2):
            model(x)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            model(x)
            times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", help="trained tinydepth model.pt")
    ap.add_argument("--checkpoint-s", help="trained tinydepth-s model.pt")
    ap.add_argument("--data", help="dataset for calibration and the float-vs-int8 metrics")
    ap.add_argument("--size", type=int, default=320, help="input side for the metrics (latency is always 320)")
    ap.add_argument("--max-pairs", type=int, default=20)
    ap.add_argument("--calibration", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()

    torch.set_num_threads(1)
    torch.manual_seed(0)
    x320 = torch.rand(1, 8, 320, 320) * torch.tensor([1.0] * 6 + [4.0] * 2).view(1, 8, 1, 1)
    ds = None
    if args.data:
        ds = TinyDepthPairs(args.data, args.size, None)
        ds = Subset(ds, list(range(min(args.max_pairs, len(ds)))))
    print(f"torch {torch.__version__}, 1 thread, quantised engine {torch.backends.quantized.engine}")
    print(f"{'model':<12}{'params':>11}{'float MB':>10}{'int8 MB':>9}{'float ms':>10}{'int8 ms':>9}{'int8/float':>11}")
    rows = []
    for name, ck in (("tinydepth", args.checkpoint), ("tinydepth-s", args.checkpoint_s)):
        model = (load_model(ck) if ck else build(name)).eval()
        if ds is not None:
            calib = [ds[i]["input"][None] for i in range(min(args.calibration, len(ds)))]
        else:
            calib = [torch.rand(1, 8, 320, 320) * x320.amax((2, 3), keepdim=True) for _ in range(args.calibration)]
        q = load_exported(export(quantize_int8(model, calib), calib[0]))
        int8_bytes = len(export(quantize_int8(model, calib), x320))
        t_f, t_q = latency_ms(model, x320, args.repeats), latency_ms(q, x320, args.repeats)
        print(
            f"{name:<12}{count_parameters(model):>11,}{float_size_bytes(model) / 1e6:>10.2f}{int8_bytes / 1e6:>9.3f}"
            f"{t_f:>10.1f}{t_q:>9.1f}{t_q / t_f:>11.2f}"
        )
        rows.append((name, model, q, ck))
    print(
        "thesis Table 5.1: TinyDepth 15.782 M / 61 MB / 17.9 ms (RTX 2070 GPU); "
        "TinyDepth-S 0.156 M / 0.644 MB int8 / 4.3 ms (GPU), 4.3-4.5 Hz on a Raspberry Pi 4 core"
    )

    if ds is not None:
        loader = DataLoader(ds, batch_size=1)
        print(f"\nfloat vs int8 on {args.data} ({len(ds)} pairs at {args.size}x{args.size}):")
        for name, model, q, ck in rows:
            if not ck:
                continue
            f = evaluate(model, loader, torch.device("cpu"), baseline=False)["tinydepth"]
            i = evaluate(q, loader, torch.device("cpu"), baseline=False)["tinydepth"]
            print(
                f"  {name}: float RMSE {f['rmse']:.4f} REL {f['rel']:.4f} d1 {f['delta1']:.4f} | "
                f"int8 RMSE {i['rmse']:.4f} REL {i['rel']:.4f} d1 {i['delta1']:.4f} | "
                f"int8 - float: RMSE {i['rmse'] - f['rmse']:+.4f}, d1 {i['delta1'] - f['delta1']:+.4f}"
            )
    else:
        with torch.no_grad():
            for name, model, q, _ in rows:
                d = (model(x320) - q(x320)).abs()
                print(
                    f"{name}: untrained weights, |int8 - float| mean {float(d.mean()):.4f} m, "
                    f"max {float(d.max()):.4f} m (give --checkpoint* and --data for metrics)"
                )


if __name__ == "__main__":
    main()
