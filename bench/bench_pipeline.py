"""Pipeline benchmark: ground-truth frames/s through the Dask pool, 2-worker speed-up, loader samples/s.

    python bench/bench_pipeline.py [--scenes 4] [--resolution 640x480]

Every figure is measured in this process against a baseline measured in the same run
(one worker for the pool, the in-process renderer for orchestration overhead); cluster
start-up is excluded, since it is paid once per render command.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

from distributed import Client, LocalCluster
from torch.utils.data import DataLoader

from worldgen.data import WorldGenDataset
from worldgen.generators import generate_scene
from worldgen.jobs import render_dataset
from worldgen.renderers import make_renderer
from worldgen.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]


def timed_render(spec, out: Path, workers: int) -> float:
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as lc, Client(lc) as client:
        client.run(lambda: __import__("worldgen.writer"))  # imports are start-up, not rendering
        t0 = time.perf_counter()
        report = render_dataset(spec, out, progress=False, client=client)
        elapsed = time.perf_counter() - t0
    assert not report.failed, report.failed
    return elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "scenespecs" / "pile.toml"))
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--resolution", default="640x480")
    args = ap.parse_args()
    w, h = map(int, args.resolution.split("x"))
    spec = load_spec(args.spec, [f"dataset.scenes={args.scenes}", f"camera.resolution=[{w},{h}]"])
    frames = spec.dataset.scenes * spec.dataset.frames
    print(f"spec {Path(args.spec).name}: {spec.dataset.scenes} scenes x {spec.dataset.frames} frames at {w}x{h}, "
          f"modalities {', '.join(spec.outputs.modalities())}")

    # In-process: generation + rendering only, no files, no Dask.
    renderer = make_renderer(spec)
    t0 = time.perf_counter()
    gen_time = 0.0
    for i in range(spec.dataset.scenes):
        g0 = time.perf_counter()
        scene = generate_scene(spec, i)
        gen_time += time.perf_counter() - g0
        renderer.render(scene, 0, set(spec.outputs.modalities()))
    bare = time.perf_counter() - t0
    print(f"in-process   : {frames / bare:6.2f} frames/s  ({gen_time / bare:.0%} of it scene generation + physics)")

    with tempfile.TemporaryDirectory(prefix="worldgen-bench-") as tmp:
        t1 = timed_render(spec, Path(tmp) / "one", 1)
        t2 = timed_render(spec, Path(tmp) / "two", 2)
        print(f"pool, 1 worker : {frames / t1:6.2f} frames/s per worker  (pool+writing cost x{t1 / bare:.2f} "
              f"of in-process)")
        print(f"pool, 2 workers: {frames / t2 / 2:6.2f} frames/s per worker  speed-up over 1 worker x{t1 / t2:.2f}")

        for workers in (0, 2):
            ds = WorldGenDataset(Path(tmp) / "one", ["rgb", "depth", "flow_fw", "flow_fw_valid", "instance"])
            loader = DataLoader(ds, batch_size=4, num_workers=workers, shuffle=True)
            t0 = time.perf_counter()
            n = sum(len(b["frame"]) for b in loader)
            dt = time.perf_counter() - t0
            print(f"loader, num_workers={workers}: {n / dt:7.1f} samples/s (first epoch, checksums verified)")


if __name__ == "__main__":
    main()
