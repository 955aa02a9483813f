"""Cost of the sensor models relative to the plain render of the same camera, measured in one process.

    python bench/bench_sensors.py [--resolution 160 120] [--frames 4] [--repeat 3]

Prints seconds per frame for: the plain camera (the baseline), + ToF 8x8 (its own 128x128 depth render),
+ the realistic ToF model (normals and ids too, at the sensor's 15 Hz reading times, plus the exact reading),
+ lens (padded render + remap + noise), + events (adaptive sub-frames), and each as a ratio to the
baseline. Shared CPUs make absolute numbers noisy; the ratios are the point.
"""

from __future__ import annotations

import argparse
import time
import tomllib
from pathlib import Path

from worldgen.generators import generate_scene
from worldgen.renderers import make_renderer
from worldgen.sensors.pipeline import render_camera
from worldgen.spec import validate_data

ROOT = Path(__file__).resolve().parents[1]


def spec_with(sensors, resolution, frames):
    data = tomllib.loads((ROOT / "scenespecs" / "pile.toml").read_text())
    data["dataset"].update(scenes=1, frames=frames)
    data["camera"]["resolution"] = list(resolution)
    data["sensors"] = sensors
    return validate_data(data, "bench")


def timed(spec, repeat):
    scene = generate_scene(spec, 0)
    renderer = make_renderer(spec)
    outputs = set(spec.outputs.modalities())
    best = float("inf")
    info = ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        frames = render_camera(spec, scene, 0, renderer, outputs)
        best = min(best, time.perf_counter() - t0)
        if "events_t" in frames[0]:
            info = f"{sum(len(f['events_t']) for f in frames)} events"
    return best / spec.dataset.frames, info


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", type=int, nargs=2, default=(160, 120))
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    cam = {"kind": "camera", "name": "c"}
    cases = {
        "plain camera (baseline)": [cam],
        "+ tof 8x8": [cam, {"kind": "tof", "name": "l5", "attach": "c"}],
        "+ tof 8x8, realistic": [cam, {"kind": "tof", "name": "l5", "attach": "c", "realistic": {"ambient": 0.05}}],
        "+ lens (barrel, CA, noise)": [
            {
                **cam,
                "lens": {
                    "k1": -0.2,
                    "chromatic_aberration": 0.003,
                    "vignetting": 0.5,
                    "full_well": 2000.0,
                    "read_noise": 3.0,
                },
            }
        ],
        "+ events (adaptive)": [{**cam, "events": {"voxel_bins": 5}}],
    }
    base = None
    print(f"resolution {a.resolution[0]}x{a.resolution[1]}, {a.frames} frames, best of {a.repeat}")
    for name, sensors in cases.items():
        sec, info = timed(spec_with(sensors, a.resolution, a.frames), a.repeat)
        base = base or sec
        print(f"{name:30s} {sec * 1e3:8.1f} ms/frame   x{sec / base:5.2f}   {info}")


if __name__ == "__main__":
    main()
