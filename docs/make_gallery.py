"""Render docs/gallery.md: one Cycles frame of every shipped spec, and the city in every preset and weather.

    python docs/make_gallery.py                      # all of them, 320x240, 24 samples (a few minutes on 2 cores)
    python docs/make_gallery.py --only city_night    # one picture
    python docs/make_gallery.py --size 160 120 --samples 8 --out /tmp/gallery   # a quick look

Each picture is scene 0, frame 0 of its spec with the overrides listed in ``PICTURES``; the PNGs
are sRGB images quantised to a 256-colour palette (Pillow, installed with scikit-image) to keep
the repository small, written to gallery/ next to gallery.md; the page lists the overrides that
made each.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "scenespecs"

IMAGES = "gallery"  # folder of the PNGs, next to gallery.md
CITY = "city.toml"
PICTURES = {  # name -> (spec, overrides, caption)
    "pile": ("pile.toml", ['render.cycles.lighting.preset="midday"'], "the settled pile (flagship spec)"),
    "pile_falling": (
        "pile_falling.toml",
        ['render.cycles.lighting.preset="midday"'],
        "objects in flight (falling variant, frame 0)",
    ),
    "pile_cycles": ("pile_cycles.toml", [], "procedural and photo textures with variational relief"),
    "fragmentation": ("fragmentation.toml", ['render.cycles.lighting.preset="midday"'], "a projectile and its target"),
    "rig": ("rig.toml", ['render.cycles.lighting.preset="midday"'], "the rig spec's first camera"),
    "sensors": ("sensors.toml", ['render.cycles.lighting.preset="midday"'], "the sensors spec's first camera"),
    "tinydepth_pile": ("tinydepth_pile.toml", ['render.cycles.lighting.preset="midday"'], "TinyDepth's pile"),
    "tinydepth_city": (
        "tinydepth_city.toml",
        ['render.cycles.lighting.preset="midday"'],
        "TinyDepth's street-level city (training mix)",
    ),
    "tinydepth_forest": (
        "tinydepth_forest.toml",
        ['render.cycles.lighting.preset="midday"'],
        "TinyDepth's forest (training mix)",
    ),
    "tinydepth_gap": (
        "tinydepth_gap.toml",
        ['render.cycles.lighting.preset="midday"'],
        "TinyDepth's gap (training mix)",
    ),
    "tinydepth_fragmentation": (
        "tinydepth_fragmentation.toml",
        ['render.cycles.lighting.preset="midday"'],
        "TinyDepth's held-out fragmentation",
    ),
    "gap": ("gap.toml", ['render.cycles.lighting.preset="midday"'], "a wall with holes of unknown shape (task scene)"),
    "forest": ("forest.toml", ['render.cycles.lighting.preset="midday"'], "an obstacle field (task scene)"),
    "street": (
        "street.toml",
        ['render.cycles.lighting.preset="midday"'],
        "the car's street task (flybench): a Helsinki road at the car's 0.5 m eye height, cars parked in the lanes",
    ),
    "dodge": (
        "dodge.toml",
        ['render.cycles.lighting.preset="midday"'],
        "objects thrown at a hovering camera (task scene)",
    ),
    "city_midday": (CITY, ['render.cycles.lighting.preset="midday"'], "city, midday"),
    "city_sunset": (
        CITY,
        ['render.cycles.lighting.preset="sunset"', 'render.cycles.lighting.sky="sky_texture"'],
        "city, sunset (sky texture)",
    ),
    "city_night": (CITY, ['render.cycles.lighting.preset="night"'], "city, night: street lamps and lit windows"),
    "city_fog": (
        CITY,
        ['render.cycles.lighting.preset="midday"', 'render.cycles.lighting.weather="fog"'],
        "city, fog (scaled to the scene)",
    ),
    "city_rain": (
        CITY,
        [
            'render.cycles.lighting.preset="midday"',
            'render.cycles.lighting.weather="rain"',
            "render.cycles.lighting.rain_drops=3000",
        ],
        "city, rain: streaks, wet surfaces, grey sky",
    ),
    "city_street": (
        CITY,
        ['render.cycles.lighting.preset="midday"', 'generator.city.camera.preset="street"'],
        "city, street-level camera",
    ),
}


def render_picture(name: str, size: tuple[int, int], samples: int):
    """(H, W, 3) uint8 sRGB of scene 0, frame 0."""
    from worldgen.generators import generate_scene
    from worldgen.preview import rgb_to_display
    from worldgen.renderers import make_renderer
    from worldgen.spec import load_spec

    spec_name, overrides, _ = PICTURES[name]
    spec = load_spec(
        SPECS / spec_name,
        [
            'render.renderer="cycles"',
            f"camera.resolution=[{size[0]},{size[1]}]",
            f"render.cycles.samples={samples}",
            "dataset.frames=1",
            *overrides,
        ],
    )
    scene = generate_scene(spec, 0)
    return rgb_to_display(make_renderer(spec).render(scene, 0, {"rgb"})[0]["rgb"])


def small_png(rgb) -> bytes:
    """PNG bytes of an (H, W, 3) uint8 image with an adaptive 256-colour palette (dithered)."""
    import io

    from PIL import Image

    image = Image.fromarray(rgb).quantize(
        colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.FLOYDSTEINBERG
    )
    buf = io.BytesIO()
    image.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def write_page(out: Path, size, samples) -> None:
    lines = [
        "# Gallery",
        "",
        "One Cycles frame (scene 0, frame 0) of every shipped spec, and the city under every lighting",
        f"preset and weather; {size[0]}x{size[1]} pixels, {samples} samples, denoised. Made by",
        "`python docs/make_gallery.py` (rerun it to refresh every picture; `--only NAME` for one).",
        "",
    ]
    for name, (spec, overrides, caption) in PICTURES.items():
        if (out / IMAGES / f"{name}.png").is_file():
            sets = " ".join(f"--set '{o}'" for o in overrides)
            lines += [
                f"### {name}: {caption}",
                "",
                f"![{name}]({IMAGES}/{name}.png)",
                "",
                f"`scenespecs/{spec}` {sets}".rstrip(),
                "",
            ]
    (out / "gallery.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="*", choices=sorted(PICTURES), help="render only these pictures")
    p.add_argument("--size", nargs=2, type=int, default=(320, 240), metavar=("W", "H"))
    p.add_argument("--samples", type=int, default=24)
    p.add_argument("--out", type=Path, default=ROOT / "docs")
    args = p.parse_args(argv)
    from worldgen.format import atomic_write_bytes

    (args.out / IMAGES).mkdir(parents=True, exist_ok=True)
    for name in args.only or list(PICTURES):
        t = time.perf_counter()
        png = small_png(render_picture(name, tuple(args.size), args.samples))
        atomic_write_bytes(args.out / IMAGES / f"{name}.png", png)
        print(f"{name}: {time.perf_counter() - t:.1f} s, {len(png) // 1024} KiB", flush=True)
    write_page(args.out, args.size, args.samples)
    return 0


if __name__ == "__main__":
    sys.exit(main())
