"""Cycles benchmark: WorldGen's Cycles renderer vs a bare bpy script rendering the identical scene.

    python bench/bench_cycles.py [--resolution 160x120] [--samples 16] [--frames 4] [--repeats 3]

Prints, measured in this process on the shipped pile spec (scene 0):

- overhead = (time per frame through ``CyclesRenderer.render``: reset, scene build, render, pass
  reading and conversion to our modalities) / (time per frame of a bare bpy script that opens
  the identical Blender scene, saved once as a .blend, and renders the same passes to EXR);
- raycast / cycles = exact ray-cast GT time per frame / Cycles time per frame.

Each figure is the median of ``--repeats`` alternating runs, so machine load hits both sides.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from worldgen.generators import generate_scene
from worldgen.renderers import make_renderer
from worldgen.renderers.cycles import process
from worldgen.renderers.raycast import MODALITIES, RaycastRenderer
from worldgen.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]


def bare_render(bpy, blend: Path, out: Path, frames: int) -> float:
    """What a hand-written bpy script does: open the scene and render the animation to EXR."""
    t = time.perf_counter()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    process.render_animation(bpy, out, frames)
    return time.perf_counter() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--resolution", default="160x120")
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--frames", type=int, default=4)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    w, h = (int(x) for x in a.resolution.split("x"))
    spec = load_spec(
        ROOT / "scenespecs" / "pile_cycles.toml",
        [f"camera.resolution=[{w},{h}]", f"dataset.frames={a.frames}", f"render.cycles.samples={a.samples}"],
    )
    scene = generate_scene(spec, 0)
    renderer = make_renderer(spec)
    modalities = set(MODALITIES)

    def save_scene(bpy, blend: Path) -> None:
        """The identical Blender scene: our build with the same passes, saved once."""
        renderer.build(bpy, scene, 0)
        renderer._enable_passes(bpy, modalities - {"rgb"}, False)
        for image in bpy.data.images:  # generated textures live in memory: pack them into the file
            image.pack()
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), compress=False)

    ours, bare, exact = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        blend = tmp / "scene.blend"
        process.blender(save_scene, blend)
        renderer.render(scene, 0, modalities)  # warm-up (kernel loading, caches)
        for r in range(a.repeats):
            t = time.perf_counter()
            renderer.render(scene, 0, modalities)
            ours.append((time.perf_counter() - t) / a.frames)
            bare.append(process.blender(bare_render, blend, tmp / f"bare{r}", a.frames) / a.frames)  # bpy's thread
            t = time.perf_counter()
            RaycastRenderer().render(scene, 0, modalities)
            exact.append((time.perf_counter() - t) / a.frames)
    o, b, e = statistics.median(ours), statistics.median(bare), statistics.median(exact)
    print(f"scene 0 of pile_cycles.toml, {w}x{h}, {a.samples} samples, {a.frames} frames, {a.repeats} repeats")
    print(f"worldgen cycles : {o * 1000:8.1f} ms/frame")
    print(f"bare bpy script : {b * 1000:8.1f} ms/frame")
    print(f"raycast GT      : {e * 1000:8.1f} ms/frame")
    print(f"overhead ratio (worldgen / bare)  = {o / b:.3f}   (target <= 1.05)")
    print(f"raycast / cycles time             = {e / o:.3f}")


if __name__ == "__main__":
    main()
