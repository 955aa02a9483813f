"""Loader benchmark: WorldGenDataset samples/s per EXR codec vs np.load of the same arrays stored uncompressed.

    python bench/bench_loader.py [--resolution 320x240] [--frames 12] [--repeats 7] [--codecs none,zip,...]

One core (torch and OpenEXR single-threaded), one process. For each `[outputs] compression`
(and half floats), the shipped pile spec is rendered once at the resolution; then, alternating
in every repeat so machine load hits both sides, one epoch of ``WorldGenDataset(root, ["rgb",
"depth", "flow_fw"])[i]`` and one epoch of ``np.load`` of those arrays saved as plain ``.npy``
(the uncompressed-read limit) are timed. Prints per codec: bytes per sample (all modalities),
first-epoch samples/s (every file's sha256 checked), later-epoch samples/s (checked once per
process already) and its ratio to the np.load limit (medians over the repeats), and the time to
encode one sample's EXRs (every image modality) with the codec. The files are in the page cache
in both cases: this measures decoding, not the disk.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from worldgen import writer
from worldgen.data import WorldGenDataset
from worldgen.exr import COMPRESSIONS, write_exr
from worldgen.format import MODALITIES, exr_planes
from worldgen.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]
WANTED = ["rgb", "depth", "flow_fw"]


def render(spec_path: str, out: Path, width: int, height: int, frames: int, codec: str, half: bool) -> None:
    spec = load_spec(
        spec_path,
        [
            "dataset.scenes=1",
            f"dataset.frames={frames}",
            f"camera.resolution=[{width},{height}]",
            f'outputs.compression="{codec}"',
            f"outputs.half_float={str(half).lower()}",
        ],
    )
    writer.prepare(out, writer.dataset_metadata(spec))
    writer.write_shard(spec, 0, out)


def epoch(fn, n: int) -> float:
    t = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - t) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "scenespecs" / "pile.toml"))
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument(
        "--codecs",
        default=",".join(
            ["none", "none+half", "zip", "zip+half", "zips", "piz", "rle"]
            + (["zstd"] if "zstd" in COMPRESSIONS else [])
        ),
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    w, h = map(int, args.resolution.split("x"))
    print(
        f"loader: {'+'.join(WANTED)} at {w}x{h}, {args.frames} samples, 1 core, medians of {args.repeats} "
        f"alternating repeats (shared machine: ratios are the figure)"
    )
    with tempfile.TemporaryDirectory(prefix="worldgen-bench-loader-") as tmp:
        tmp = Path(tmp)
        roots = {}
        for name in args.codecs.split(","):
            codec, half = name.split("+")[0], name.endswith("+half")
            roots[name] = tmp / name
            render(args.spec, roots[name], w, h, args.frames, codec, half)
        # The limit: the same float arrays (HWC, as a NumPy user would store them) as plain .npy files.
        ref = WorldGenDataset(roots[next(iter(roots))], WANTED)
        npy = tmp / "npy"
        npy.mkdir()
        for i in range(len(ref)):
            s = ref[i]
            for m in WANTED:
                np.save(npy / f"{i}-{m}.npy", s[m].numpy().transpose(1, 2, 0).squeeze())
        n = len(ref)

        def baseline(i):
            return [np.load(npy / f"{i}-{m}.npy") for m in WANTED]

        every = [m["name"] for m in ref.reader.meta["modalities"] if MODALITIES[m["name"]].file == "exr"]
        arrays = {
            m: t.numpy().transpose(1, 2, 0).squeeze(-1) if t.shape[0] == 1 else t.numpy().transpose(1, 2, 0)
            for m, t in WorldGenDataset(roots[next(iter(roots))], every)[0].items()
            if m in every
        }
        arrays = {m: a.astype(MODALITIES[m].dtype) for m, a in arrays.items()}

        def encode(codec: str, half: bool) -> float:
            t = time.perf_counter()
            for m, a in arrays.items():
                write_exr(tmp / f"enc-{m}.exr", exr_planes(m, a, half=half), codec)
            return time.perf_counter() - t

        print(
            f"{'codec':10s} {'kB/sample':>9s} {'1st epoch/s':>11s} {'later/s':>9s} {'np.load/s':>9s} {'ratio':>6s} "
            f"{'encode ms':>9s}"
        )
        for name, root in roots.items():
            size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file() and p.suffix in (".exr", ".npz"))
            first = epoch(WorldGenDataset(root, WANTED).__getitem__, n)
            ds = WorldGenDataset(root, WANTED)
            epoch(ds.__getitem__, n)  # checksums verified once per process
            later, base = [], []
            for _ in range(args.repeats):
                base.append(epoch(baseline, n))
                later.append(epoch(ds.__getitem__, n))
            lt, bt = statistics.median(later), statistics.median(base)
            enc = statistics.median(encode(name.split("+")[0], name.endswith("+half")) for _ in range(args.repeats))
            print(
                f"{name:10s} {size / n / 1e3:9.0f} {1 / first:11.0f} {1 / lt:9.0f} {1 / bt:9.0f} {bt / lt:6.2f} "
                f"{enc * 1e3:9.1f}"
            )


if __name__ == "__main__":
    main()
