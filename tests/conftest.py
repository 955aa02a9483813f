"""Shared fixtures: a tiny pile spec that renders in well under a second per scene."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import textwrap
from pathlib import Path

import pytest

# Hermetic runs: processed assets are cached on disk; never reuse (or pollute) the user's cache.
# Set at import time so subprocesses and Dask workers started by tests inherit it.
os.environ["WORLDGEN_CACHE"] = tempfile.mkdtemp(prefix="worldgen-test-cache-")
atexit.register(shutil.rmtree, os.environ["WORLDGEN_CACHE"], ignore_errors=True)

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "scenespecs"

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


@pytest.fixture
def tiny_spec_path(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(textwrap.dedent(TINY))
    return path


def render_in_process(spec, out: Path) -> Path:
    """Every shard of ``spec`` written into ``out`` in this process (no Dask), then its shard index (as a
    render leaves it): the tests' reference datasets."""
    from worldgen import index, writer

    meta = writer.dataset_metadata(spec)
    writer.prepare(out, meta)
    for s in range(writer.shard_count(spec)):
        writer.write_shard(spec, s, out)
    index.rebuild(out, meta)
    return out


def tree_bytes(root: Path) -> dict[str, bytes]:
    """Every file under root (except the lock), keyed by relative path: compare datasets byte for byte."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".worldgen.lock"
    }
