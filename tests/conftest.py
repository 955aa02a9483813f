"""Shared fixtures: a tiny pile spec that renders in well under a second per scene."""

from __future__ import annotations

import importlib.util
import textwrap
from pathlib import Path

import pytest

from worldgen.testing import TINY_PILE as TINY
from worldgen.testing import hermetic_cache
from worldgen.testing import render_in_process as render_in_process
from worldgen.testing import tree_bytes as tree_bytes

hermetic_cache()  # at import time: subprocesses and Dask workers started by tests inherit it

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "scenespecs"


def require_bpy() -> None:
    """Skip the caller (a test or, at import, its module) where bpy is not installed, without importing it: Blender
    starts on the thread that imports bpy, which must be WorldGen's Blender thread (renderers/cycles/process.py)."""
    if importlib.util.find_spec("bpy") is None:
        pytest.skip("bpy is not installed", allow_module_level=True)


@pytest.fixture
def tiny_spec_path(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(textwrap.dedent(TINY))
    return path
