"""Fixtures: a tiny rendered pile with forward and backward flow, depth, ids and boundaries (64 x 48, 2 scenes x
3 frames)."""

from __future__ import annotations

import pytest

from worldgen.testing import hermetic_cache, render_spec

hermetic_cache()  # at import time: subprocesses and workers started by the tests inherit it

SPEC = """
[dataset]
name = "ajna-tiny"
seed = 5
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
resolution = [64, 48]
fov = 60
motion = "orbit"

[camera.orbit]
radius = 1.6
height = 1.0
start_angle = { uniform = [0.0, 360.0] }
degrees_per_second = 90

[outputs]
rgb = true
depth = true
instance = true
flow_fw = true
flow_bw = true
boundary = true
"""


def render(root, overrides=()):
    """The tiny spec with TOML ``overrides`` rendered in this process into ``root/out``."""
    return render_spec(root, SPEC, overrides, index=False)


@pytest.fixture(scope="session")
def render_pile():
    """render(root, overrides) -> dataset folder of the tiny spec with TOML overrides."""
    return render


@pytest.fixture(scope="session")
def pile(tmp_path_factory):
    return render(tmp_path_factory.mktemp("ajna-pile"))
