"""Control for the pool's two-worker speed-up: does bare rendering itself slow down when two run at once?

    python bench/bench_parallel_render.py [--repeats 2] [--files]

Renders 8 pile scenes at 640x480 (generation + the exact ray cast, no Dask, no files) in one child
process alone, then the same next to a second child rendering 8 other scenes. The printed slow-down
(time together / time alone, averaged over the two children) is what the machine's two cores cost each
other; ``bench_pipeline.py``'s "shards ... slower when two run at once" beyond it is the pool's write path.
With ``--files`` each child writes its scenes as shards (``writer.write_shard``: render, encode, hash,
fsync, publish) without Dask: the write path's own slow-down when two run at once, Dask excluded.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

for _key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_key] = "1"

ROOT = Path(__file__).resolve().parents[1]
SCENES = 8


def child(first: int, files: bool) -> None:
    import tempfile

    from worldgen import writer
    from worldgen.generators import generate_scene
    from worldgen.renderers import make_renderer
    from worldgen.spec import load_spec

    spec = load_spec(
        ROOT / "scenespecs" / "pile.toml", ["camera.resolution=[640,480]", f"dataset.scenes={first + SCENES}"]
    )
    renderer, modalities = make_renderer(spec), set(spec.outputs.modalities())
    generate_scene(spec, first)  # imports and asset caches are start-up, not rendering
    with tempfile.TemporaryDirectory(prefix="worldgen-bench-") as out:
        writer.prepare(Path(out), writer.dataset_metadata(spec))
        t = time.perf_counter()
        for i in range(first, first + SCENES):  # one scene per shard in pile.toml
            if files:
                writer.write_shard(spec, i, out)
            else:
                renderer.render(generate_scene(spec, i), 0, modalities)
        print(time.perf_counter() - t)


def run(firsts: list[int], files: bool) -> list[float]:
    extra = ["--files"] if files else []
    procs = [
        subprocess.Popen([sys.executable, __file__, "--child", str(f), *extra], stdout=subprocess.PIPE, text=True)
        for f in firsts
    ]
    return [float(p.communicate()[0].split()[-1]) for p in procs]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--files", action="store_true", help="write the scenes as shards (no Dask) instead")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        return child(args.child, args.files)
    print(f"load average {os.getloadavg()}; {'shards written' if args.files else 'bare rendering'}")
    for r in range(args.repeats):
        a, b = run([0], args.files)[0], run([SCENES], args.files)[0]
        ta, tb = run([0, SCENES], args.files)
        print(
            f"repeat {r}: alone {a:.2f} s / {b:.2f} s, together {ta:.2f} s / {tb:.2f} s: "
            f"slow-down x{(ta / a + tb / b) / 2:.3f}"
        )


if __name__ == "__main__":
    main()
