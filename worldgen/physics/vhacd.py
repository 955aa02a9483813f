"""Convex decomposition (V-HACD via pybullet) of a mesh into an .obj of convex parts, cached on disk by content."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import trimesh

from ..cache import cache_dir, content_key, write_atomic
from .model import PhysicsError

VHACD_RESOLUTION = 100_000


def convex_decomposition(mesh: trimesh.Trimesh, resolution: int = VHACD_RESOLUTION) -> Path:
    """An .obj of convex parts approximating ``mesh`` (V-HACD via pybullet), cached by content.

    Bullet loads a multi-object .obj as a compound of convex hulls. V-HACD takes about a second
    per mesh, so results are kept in the on-disk cache (``$WORLDGEN_CACHE/vhacd``).
    """
    data = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False)
    key = content_key("vhacd-v1", str(resolution), data)
    folder = cache_dir("vhacd") or Path(tempfile.gettempdir()) / f"worldgen-vhacd-{os.getuid()}"
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{key}.obj"
    if out.is_file():
        return out
    with tempfile.TemporaryDirectory() as tmp:
        src, dst, log = Path(tmp) / "in.obj", Path(tmp) / "out.obj", Path(tmp) / "log.txt"
        src.write_text(data)
        # V-HACD prints its progress on the C-level stdout: run it in a child so ours stays clean
        code = (
            f"import pybullet as p; c = p.connect(p.DIRECT); "
            f"p.vhacd({str(src)!r}, {str(dst)!r}, {str(log)!r}, resolution={int(resolution)}, physicsClientId=c)"
        )
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=600)
        if proc.returncode != 0 or not dst.is_file() or dst.stat().st_size == 0:
            raise PhysicsError(f"V-HACD convex decomposition failed: {proc.stderr.decode(errors='replace')[-200:]}")
        write_atomic(out, dst.read_bytes())
        if not out.is_file():  # cache not writable: keep a private copy for this process
            out = Path(tempfile.mkdtemp()) / f"{key}.obj"
            out.write_bytes(dst.read_bytes())
    return out
