"""A Cycles worker renders many scenes in one process with bounded memory (BlenderProc #400, #920, #1167)."""

from __future__ import annotations

import gc

import numpy as np
from conftest import SPECS, require_bpy  # noqa: E402

require_bpy()

from worldgen.generators import generate_scene  # noqa: E402
from worldgen.renderers.cycles import CyclesRenderer, CyclesSettings  # noqa: E402
from worldgen.renderers.cycles.process import rss_bytes  # noqa: E402
from worldgen.spec import load_spec  # noqa: E402

SCENES = 50


def test_resident_memory_stays_flat_over_many_scenes():
    spec = load_spec(SPECS / "pile.toml", ["camera.resolution=[16,12]", "dataset.frames=2", f"dataset.scenes={SCENES}"])
    scenes = [generate_scene(spec, i % 5) for i in range(5)]  # distinct scenes, generated once
    renderer = CyclesRenderer(CyclesSettings(samples=1, denoiser="none"))
    rss = []
    for i in range(SCENES):
        out = renderer.render(scenes[i % 5], 0, {"rgb", "depth", "instance", "flow_fw"})
        assert out[0]["depth"].shape == (12, 16)
        gc.collect()
        rss.append(rss_bytes())
    baseline = float(np.mean(rss[3:6]))
    assert max(rss[6:]) <= 1.2 * baseline, [round(r / 2**20) for r in rss]
