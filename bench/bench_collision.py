"""Collision queries: ``CollisionWorld.nearest`` against evaluating every shape, per shipped scene.

    python bench/bench_collision.py [--queries 200] [--repeats 3] [scene ...]   # default: gap forest dodge street

For scene 0 of each spec (frame 0), the closed loop's query, one position at a time near the camera's start
(what flybench asks every tick), and a batch of 10,000 positions at once, are timed with ``nearest`` and with
the baseline in the same process: every shape's exact signed distance at every point, then the minimum (what
the bounds prune). Prints milliseconds per single query and per batch, medians of the repeats, and the
ratios baseline / nearest. Both give the same distances (tests/test_tasks_collision.py).
"""

from __future__ import annotations

import argparse
import statistics
import time
from functools import partial
from pathlib import Path

import numpy as np

from worldgen.collision import CollisionWorld
from worldgen.generators import generate_scene
from worldgen.spec import load_spec

SPECS = Path(__file__).resolve().parents[1] / "scenespecs"


def every_shape(world: CollisionWorld, p: np.ndarray) -> np.ndarray:
    return np.min([s.signed_distance(np.atleast_2d(p)) for s in world.shapes], axis=0)


def timed(fn, points) -> float:
    t = time.perf_counter()
    for q in points:
        fn(q)
    return (time.perf_counter() - t) / len(points)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("scenes", nargs="*", default=["gap", "forest", "dodge", "street"])
    args = ap.parse_args()
    head = ("scene", "shapes", "single ms", "baseline", "ratio", "10k ms", "baseline", "ratio")
    print(" ".join(f"{h:>9}" if i else f"{h:8}" for i, h in enumerate(head)))
    for name in args.scenes:
        scene = generate_scene(load_spec(SPECS / f"{name}.toml", ["camera.resolution=[32,24]"]), 0)
        world = CollisionWorld.from_scene(scene, 0)
        rng = np.random.default_rng(0)
        near = scene.cameras[0].poses[0][:3, 3] + rng.normal(0, 3, (args.queries, 3))
        batch = scene.cameras[0].poses[0][:3, 3] + rng.normal(0, 3, (10_000, 3))
        runs: dict[str, list[float]] = {k: [] for k in ("single", "single_base", "batch", "batch_base")}
        base = partial(every_shape, world)
        world.nearest(batch), base(batch)  # trimesh's lazily built caches (R-trees, ray intersectors) are start-up
        for _ in range(args.repeats):  # interleaved
            runs["single"].append(timed(world.nearest, near))
            runs["single_base"].append(timed(base, near))
            runs["batch"].append(timed(world.nearest, [batch]))
            runs["batch_base"].append(timed(base, [batch]))
        m = {k: statistics.median(v) * 1e3 for k, v in runs.items()}
        print(
            f"{name:8} {len(world.shapes):9d} {m['single']:9.2f} {m['single_base']:9.2f} "
            f"{m['single_base'] / m['single']:9.1f} {m['batch']:9.0f} {m['batch_base']:9.0f} "
            f"{m['batch_base'] / m['batch']:9.1f}"
        )


if __name__ == "__main__":
    main()
