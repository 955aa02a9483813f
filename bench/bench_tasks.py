"""Task scenes: generation, exact rendering, task ground truth (masks + safe point) and collision queries.

For each shipped task spec (scene 0, 320x240, the spec's frames) this times, in one process and
interleaved over ``--repeats`` rounds: building the scene, the ray-cast render of depth + instance ids
(what the masks need), the task masks and safe points of every frame, and 10,000 collision queries at
the scene's first frame. Printed: medians in seconds, and the task ground truth's cost as a ratio of
the render it rides on (the baseline, timed in the same round).

    python bench/bench_tasks.py              # gap, forest, dodge
    python bench/bench_tasks.py --repeats 5

Numbers on a shared machine are noisy; compare the ratios from one run.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from worldgen.collision import CollisionWorld
from worldgen.generators import generate_scene
from worldgen.renderers.raycast import RaycastRenderer
from worldgen.spec import load_spec
from worldgen.tasks import add_task_outputs

SPECS = Path(__file__).resolve().parents[1] / "scenespecs"


def one_round(name: str) -> dict[str, float]:
    spec = load_spec(SPECS / f"{name}.toml", ["camera.resolution=[320,240]"])
    t0 = time.perf_counter()
    scene = generate_scene(spec, 0)
    t1 = time.perf_counter()
    frames = RaycastRenderer().render(scene, 0, {"depth", "instance"})
    t2 = time.perf_counter()
    add_task_outputs(scene, 0, frames)
    t3 = time.perf_counter()
    world = CollisionWorld.from_scene(scene, 0)
    pts = np.random.default_rng(0).uniform([-1, -2, 0.2], [8, 8, 2.5], (10_000, 3))
    world.distance(pts, 0.1)
    t4 = time.perf_counter()
    return {
        "generate": t1 - t0,
        "render": t2 - t1,
        "task_truth": t3 - t2,
        "collision_10k": t4 - t3,
        "frames": scene.frames,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("tasks", nargs="*", default=["gap", "forest", "dodge"])
    args = ap.parse_args()
    rounds = {t: [] for t in args.tasks}
    for _ in range(args.repeats):  # interleaved: every task once per round
        for t in args.tasks:
            rounds[t].append(one_round(t))
    print(
        f"{'task':8} {'frames':>6} {'generate':>9} {'render':>8} {'task_truth':>10} {'ratio':>7} {'collision_10k':>13}"
    )
    for t, rs in rounds.items():
        med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        ratio = statistics.median(r["task_truth"] / r["render"] for r in rs)
        print(
            f"{t:8} {int(med['frames']):6d} {med['generate']:9.3f} {med['render']:8.3f} {med['task_truth']:10.3f} "
            f"{ratio:7.3f} {med['collision_10k']:13.3f}"
        )


if __name__ == "__main__":
    main()
