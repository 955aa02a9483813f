"""Shared fixtures: a tiny pile spec that renders in well under a second per scene."""

from __future__ import annotations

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


@pytest.fixture
def tiny_spec_path(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(textwrap.dedent(TINY))
    return path
