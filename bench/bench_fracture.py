"""Fracture and fragmentation timings, as ratios to a baseline measured in the same process.

Baseline: generating one scene of the shipped pile spec (physics included). Measured: Voronoi
fracture of a procedural mug into N pieces, and one scene of the shipped fragmentation spec.
Run: python bench/bench_fracture.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from worldgen.asset_library import make
from worldgen.fracture import fracture, inside_points
from worldgen.generators import generate_scene
from worldgen.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]


def best(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main():
    pile = load_spec(ROOT / "scenespecs" / "pile.toml")
    frag = load_spec(ROOT / "scenespecs" / "fragmentation.toml")
    generate_scene(pile, 0), generate_scene(frag, 0)  # warm caches (assets, imports)
    base = best(lambda: generate_scene(pile, 0))
    print(f"baseline: pile scene 0            {base * 1e3:8.1f} ms  (1.00)")
    mug, _ = make("mug", 0)
    for n in (8, 16, 32, 64):
        seeds = inside_points(mug, n, np.random.default_rng(0))
        t = best(lambda seeds=seeds: fracture(mug, seeds))
        print(f"fracture mug into {n:3d} cells       {t * 1e3:8.1f} ms  ({t / base:.2f})")
    t = best(lambda: generate_scene(frag, 0))
    print(f"fragmentation scene 0 (12 frames) {t * 1e3:8.1f} ms  ({t / base:.2f})")


if __name__ == "__main__":
    main()
