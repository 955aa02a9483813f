"""What the test suites of WorldGen and of its consumers share: a hermetic asset cache, a tiny pile spec
that renders in well under a second per scene, in-process rendering into a dataset folder, and a
byte-for-byte view of a dataset (like ``numpy.testing``: public, but for tests)."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import textwrap
from pathlib import Path

TINY_PILE = """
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

_cache: str | None = None


def hermetic_cache() -> str:
    """Point ``WORLDGEN_CACHE`` (processed assets) at a fresh temp folder, removed at exit; once per process.

    Tests must neither reuse nor pollute the user's cache; set from a conftest at import time, so that
    subprocesses and Dask workers the tests start inherit it. Every conftest of one run shares it."""
    global _cache
    if _cache is None:
        _cache = tempfile.mkdtemp(prefix="worldgen-test-cache-")
        atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["WORLDGEN_CACHE"] = _cache
    return _cache


def render_in_process(spec, out: Path, index: bool = True) -> Path:
    """Every shard of ``spec`` written into ``out`` in this process (no Dask), then its shard index as a
    render leaves it (unless ``index`` is false): the tests' reference datasets."""
    from . import index as shard_index
    from . import writer

    meta = writer.dataset_metadata(spec)
    writer.prepare(out, meta)
    for s in range(writer.shard_count(spec)):
        writer.write_shard(spec, s, out)
    if index:
        shard_index.rebuild(out, meta)
    return out


def render_spec(root: Path, text: str, overrides: list[str] | tuple[str, ...] = (), index: bool = True) -> Path:
    """The spec ``text`` (dedented) written to ``root/spec.toml`` and rendered in this process into ``root/out``."""
    from .spec import load_spec

    root.mkdir(parents=True, exist_ok=True)
    (root / "spec.toml").write_text(textwrap.dedent(text))
    return render_in_process(load_spec(root / "spec.toml", list(overrides)), root / "out", index)


def tree_bytes(root: Path) -> dict[str, bytes]:
    """Every file under root (except the lock), keyed by relative path: compare datasets byte for byte."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".worldgen.lock"
    }
