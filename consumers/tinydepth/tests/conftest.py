"""Fixtures: a hermetic asset cache, a tiny rendered pile, and tiny piles seen by a 45° camera with a co-located
8x8 ToF, exact and realistic (the producer's data, made here, read via worldgen.data)."""

from __future__ import annotations

from pathlib import Path

import pytest

from worldgen.testing import TINY_PILE, hermetic_cache, render_spec

hermetic_cache()  # at import time: the writer, subprocesses and loader workers started by the tests inherit it


@pytest.fixture(scope="session")
def render_tiny():
    """``render(root, overrides)``: the tiny pile spec rendered in this process into ``root/out``."""
    return lambda root, overrides: render_spec(root, TINY_PILE, overrides, index=False)


TOF_SPEC = """  # a 45° square camera with a co-located 8x8 ToF, exact or realistic (test_tinydepth_readings)
[dataset]
name = "tinydepth-tiny"
seed = 3
scenes = 2
frames = 3
fps = 24
scenes_per_shard = 1

[generator]
kind = "pile"

[generator.pile]
count = { int = [2, 3] }
assets = ["primitive:cube", "primitive:sphere"]
size = { uniform = [0.3, 0.4] }
drop_height = 0.2
spread = 0.3

[generator.pile.physics]
warmup = 0.125

[camera]
resolution = [32, 32]
fov = 45
motion = "orbit"

[camera.orbit]
radius = { uniform = [1.0, 1.6] }
height = 0.8
target = [0.0, 0.0, 0.1]

[render]
renderer = "raycast"

[outputs]
rgb = true
depth = true
instance = true

[[sensors]]
kind = "tof"
name = "l5"
zones = 8
fov = 45.0
samples_per_zone = 4
"""


def render_tof_pile(root: Path, realistic: bool) -> Path:
    return render_spec(root, TOF_SPEC + ("\n[sensors.realistic]\nambient = 0.05\n" if realistic else ""), index=False)


@pytest.fixture(scope="session")
def realistic_dataset(tmp_path_factory):
    return render_tof_pile(tmp_path_factory.mktemp("td_real"), realistic=True)


@pytest.fixture(scope="session")
def exact_dataset(tmp_path_factory):
    return render_tof_pile(tmp_path_factory.mktemp("td_exact"), realistic=False)
