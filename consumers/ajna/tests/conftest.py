"""Fixtures: a tiny rendered pile with forward and backward flow, depth, ids and boundaries (64 x 48, 2 scenes x
3 frames)."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import textwrap

import pytest

os.environ.setdefault("WORLDGEN_CACHE", tempfile.mkdtemp(prefix="ajna-test-cache-"))
if os.environ["WORLDGEN_CACHE"].startswith(tempfile.gettempdir()):
    atexit.register(shutil.rmtree, os.environ["WORLDGEN_CACHE"], ignore_errors=True)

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
    from worldgen import writer
    from worldgen.spec import load_spec

    root.mkdir(parents=True, exist_ok=True)
    (root / "spec.toml").write_text(textwrap.dedent(SPEC))
    spec = load_spec(root / "spec.toml", list(overrides))
    out = root / "out"
    writer.prepare(out, writer.dataset_metadata(spec))
    for s in range(spec.dataset.scenes):
        writer.write_shard(spec, s, out)
    return out


@pytest.fixture(scope="session")
def render_pile():
    """render(root, overrides) -> dataset folder of the tiny spec with TOML overrides."""
    return render


@pytest.fixture(scope="session")
def pile(tmp_path_factory):
    return render(tmp_path_factory.mktemp("ajna-pile"))
