"""Fixtures: a hermetic asset cache, a tiny rendered pile, and tiny piles seen by a 45° camera with a co-located
8x8 ToF, exact and realistic (the producer's data, made here, read via worldgen.data)."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

# Processed assets are cached on disk; never reuse (or pollute) the user's cache. Set at import time
# so the writer, subprocesses and loader workers started by the tests inherit it.
os.environ["WORLDGEN_CACHE"] = tempfile.mkdtemp(prefix="tinydepth-test-cache-")
atexit.register(shutil.rmtree, os.environ["WORLDGEN_CACHE"], ignore_errors=True)

TINY = """
[dataset]
name = "tiny"
seed = 11
scenes = 3
frames = 3
fps = 24
scenes_per_shard = 1

[generator]
kind = "pile"

[generator.pile]
count = { int = [2, 3] }
assets = ["primitive:cube", "primitive:sphere", "pyvista:nut"]
size = { uniform = [0.2, 0.3] }
drop_height = 0.2
spread = 0.3

[generator.pile.physics]
warmup = 0.125

[camera]
resolution = [48, 36]
fov = 60
motion = "orbit"

[camera.orbit]
radius = 2.0
height = 1.2
start_angle = { uniform = [0.0, 360.0] }
"""


def render_spec(root: Path, text: str, overrides: list[str] | tuple[str, ...] = ()) -> Path:
    """The spec ``text`` rendered in this process into ``root/out`` (written to ``root/spec.toml``)."""
    from worldgen import writer
    from worldgen.spec import load_spec

    root.mkdir(parents=True, exist_ok=True)
    (root / "spec.toml").write_text(text)
    spec = load_spec(root / "spec.toml", list(overrides))
    out = root / "out"
    writer.prepare(out, writer.dataset_metadata(spec))
    for s in range(writer.shard_count(spec)):
        writer.write_shard(spec, s, out)
    return out


@pytest.fixture(scope="session")
def render_tiny():
    """``render(root, overrides)``: the tiny pile spec rendered in this process into ``root/out``."""
    return lambda root, overrides: render_spec(root, TINY, overrides)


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
    return render_spec(root, TOF_SPEC + ("\n[sensors.realistic]\nambient = 0.05\n" if realistic else ""))


@pytest.fixture(scope="session")
def realistic_dataset(tmp_path_factory):
    return render_tof_pile(tmp_path_factory.mktemp("td_real"), realistic=True)


@pytest.fixture(scope="session")
def exact_dataset(tmp_path_factory):
    return render_tof_pile(tmp_path_factory.mktemp("td_exact"), realistic=False)
