"""Issue 19's targets for a trained TinyDepth-S, under the three ToF reading models, float and int8.

    python bench/bench_tinydepth_targets.py --in-domain DIR --out-of-domain DIR [--checkpoint model.pt]
        [--torchscript int8.pt] [--size 64] [--json table.json]

Defaults: the shipped weights (consumers/tinydepth/weights/). DIRs must be rendered with [sensors.realistic]
(consumers/tinydepth/recipe.sh renders pile_heldout and fragmentation). Every metric is pooled over all
valid pixels of both views of every pair (tinydepth.evaluate); "edge" = within 3 px of an occlusion boundary.
Targets: out of domain, realistic L5: RMSE and REL >= 30 % below L5-smooth; exact reading: RMSE and REL no
worse than L5-smooth + 2 % and edge delta1 above it; in domain REL <= 0.10; int8 RMSE within 2 % of float.
Accuracy only (no timing): bench/bench_tinydepth.py keeps the latency table.
"""

from __future__ import annotations

import argparse
import json

import torch
from torch.utils.data import DataLoader

from tinydepth.augment import AugmentConfig
from tinydepth.data import READINGS, TinyDepthPairs
from tinydepth.evaluate import evaluate
from tinydepth.predict import DEFAULT_CHECKPOINT, DEFAULT_INT8
from tinydepth.quantize import load_exported
from tinydepth.train import load_model


def run(model, q, root: str, size: int, reading: str) -> dict[str, dict[str, float]]:
    noise = AugmentConfig(size=size) if reading == "thesis" else None
    loader = DataLoader(TinyDepthPairs(root, size, None, seed=0, noise_cfg=noise, reading=reading), batch_size=4)
    out = evaluate(model, loader, torch.device("cpu"))
    out["int8"] = evaluate(q, loader, torch.device("cpu"), baseline=False)["tinydepth"]
    return out


def checks(domain: str, reading: str, r: dict) -> list[tuple[str, bool]]:
    net, l5, q = r["tinydepth"], r["l5_smooth"], r["int8"]
    out = [("int8 RMSE within 2 % of float", abs(q["rmse"] - net["rmse"]) <= 0.02 * net["rmse"])]
    if domain == "out of domain" and reading == "realistic":
        out += [
            ("RMSE >= 30 % below L5-smooth", net["rmse"] <= 0.7 * l5["rmse"]),
            ("REL >= 30 % below L5-smooth", net["rel"] <= 0.7 * l5["rel"]),
        ]
    if domain == "out of domain" and reading == "exact":
        out += [
            ("RMSE no worse than L5-smooth (2 %)", net["rmse"] <= 1.02 * l5["rmse"]),
            ("REL no worse than L5-smooth (2 %)", net["rel"] <= 1.02 * l5["rel"]),
            ("edge delta1 above L5-smooth", net["edge_delta1"] > l5["edge_delta1"]),
        ]
    if domain == "in domain":
        out += [("REL <= 0.10", net["rel"] <= 0.10)]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--in-domain", required=True)
    ap.add_argument("--out-of-domain", required=True)
    ap.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT))
    ap.add_argument("--torchscript", default=str(DEFAULT_INT8))
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--json", help="also write the table here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model, q = load_model(args.checkpoint).eval(), load_exported(args.torchscript)
    print(f"{args.checkpoint} (int8: {args.torchscript}), {args.size}x{args.size}")
    print(f"{'domain':<15}{'reading':<11}{'method':<12}{'RMSE':>7}{'REL':>7}{'d1':>7}{'edge RMSE':>10}{'edge d1':>8}")
    table, verdicts = [], []
    for domain, root in (("in domain", args.in_domain), ("out of domain", args.out_of_domain)):
        for reading in READINGS:
            r = run(model, q, root, args.size, reading)
            for name, key in (("tinydepth-s", "tinydepth"), ("int8", "int8"), ("L5-smooth", "l5_smooth")):
                m = r[key]
                print(
                    f"{domain:<15}{reading:<11}{name:<12}{m['rmse']:>7.3f}{m['rel']:>7.3f}{m['delta1']:>7.3f}"
                    f"{m['edge_rmse']:>10.3f}{m['edge_delta1']:>8.3f}"
                )
            table.append({"domain": domain, "data": root, "reading": reading, "results": r})
            verdicts += [(domain, reading, what, ok) for what, ok in checks(domain, reading, r)]
    print("\ntargets:")
    for domain, reading, what, ok in verdicts:
        print(f"  {'MET ' if ok else 'MISSED'}  {domain}, {reading}: {what}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "size": args.size,
                    "checkpoint": args.checkpoint,
                    "table": table,
                    "targets": [{"domain": d, "reading": r, "target": w, "met": ok} for d, r, w, ok in verdicts],
                },
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
