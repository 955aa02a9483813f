"""What training costs per step on one CPU thread: tinydepth against tinydepth-s (the ratio sizes a CPU budget).

    python bench/bench_tinydepth_train.py [--size 64] [--batch-size 8] [--repeats 3]

One step is what train.py does per batch: the forward pass, the swapped-view forward pass (the
forward-backward loss), the backward pass and an AdamW update, on random inputs (the cost does not depend
on the values). The two models are interleaved in every repeat and the medians compared, so a machine shared
with other jobs slows both alike.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from tinydepth.model import build, swap_views


def step_seconds(name: str, x: torch.Tensor, steps: int = 2) -> float:
    model = build(name)
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    t = time.perf_counter()
    for _ in range(steps):
        (model(x).mean() + model(swap_views(x)).mean()).backward()
        opt.step()
        opt.zero_grad()
    return (time.perf_counter() - t) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    x = torch.rand(args.batch_size, 8, args.size, args.size) * 2
    times: dict[str, list[float]] = {"tinydepth-s": [], "tinydepth": []}
    for _ in range(args.repeats):
        for name in times:
            times[name].append(step_seconds(name, x))
    med = {k: statistics.median(v) for k, v in times.items()}
    for name, s in med.items():
        print(f"{name:<12} {s:.3f} s per step (batch {args.batch_size}, {args.size}x{args.size}, 1 thread)")
    print(f"tinydepth / tinydepth-s: {med['tinydepth'] / med['tinydepth-s']:.1f}x")


if __name__ == "__main__":
    main()
