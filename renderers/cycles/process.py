"""The Blender process: lazy import, per-task reset, quiet rendering into a private folder, memory.

bpy holds global state (one Blender "main database" per process) and grows when datablocks pile up
(BlenderProc #400, #920, #1167). Every render() therefore starts from
``read_factory_settings(use_empty=True)``, which frees every datablock of the previous task, and
then purges orphans; tests/test_cycles_memory.py renders many scenes in one process and checks the
resident set stays flat. Dask can additionally recycle worker processes (``--lifetime``).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

_BLENDER_THREAD: list[int] = []  # the ident of the thread that drives bpy in this process: the first to ask


def import_bpy():
    """bpy, imported on first use (it is heavy and only the Cycles path needs it).

    Importing bpy appends Blender's script folders to ``sys.path``; one of them holds a pure-Python
    ``bpy`` package. A process spawned from one that imported bpy (a Dask worker started by a test
    or a notebook) inherits that ``sys.path``, and its own ``import bpy`` would find the script
    package instead of the extension module ("No module named '_bpy'"). Those entries are dropped
    before the first import; bpy adds them back.

    Blender must be driven from one thread per process: bpy 5.0.1 driven from a second thread segfaults or
    hangs (tests/test_cycles.py, tests/test_jobs.py). The first thread to ask owns it; another gets a one-line
    error instead.
    """
    me = threading.get_ident()
    if not _BLENDER_THREAD:
        _BLENDER_THREAD.append(me)
    elif _BLENDER_THREAD[0] != me:
        raise RuntimeError(
            "render.renderer = 'cycles': another thread of this process drives Blender already, and bpy crashes or "
            "hangs when a second one does; render Cycles from one thread per process (single-threaded Dask workers)"
        )
    if "bpy" not in sys.modules:
        sys.path[:] = [p for p in sys.path if not _blender_script_folder(p)]
    try:
        import bpy
    except ImportError as e:  # pragma: no cover - depends on the install
        raise RuntimeError(f"render.renderer = 'cycles' needs the bpy package (pip install bpy==5.0.1): {e}") from None
    return bpy


def _blender_script_folder(path: str) -> bool:
    parts = Path(path).parts
    return "scripts" in parts and ("bpy" in parts or "blender" in parts)


def reset(bpy) -> None:
    """An empty Blender with factory settings: nothing of the previous task survives."""
    with quiet():
        bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.data.orphans_purge(do_local_ids=True, do_linked_ids=True, do_recursive=True)


def rss_bytes() -> int:
    """Resident set size of this process (Linux /proc)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@contextlib.contextmanager
def quiet():
    """Silence Blender's C-level stdout chatter ("Fra: ...", "Saved: ...") for the duration."""
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (e.g. captured): nothing to silence
        yield
        return
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, fd)
        os.close(saved)


@contextlib.contextmanager
def private_folder():
    """A temp folder for Blender's EXR frames, always removed (renderers return arrays, never files)."""
    with tempfile.TemporaryDirectory(prefix="worldgen-cycles-") as tmp:
        yield Path(tmp)


def render_animation(bpy, folder: Path, frames: int) -> list[Path]:
    """Render frames 0..frames-1 of the current scene to multilayer EXRs in ``folder``; their paths."""
    scene = bpy.context.scene
    settings = scene.render.image_settings
    settings.media_type = "MULTI_LAYER_IMAGE"  # bpy 5.x: the media type selects multilayer EXR
    settings.file_format = "OPEN_EXR_MULTILAYER"
    settings.color_depth = "32"
    settings.exr_codec = "NONE"
    scene.render.filepath = str(folder / "f_")
    scene.render.use_file_extension = True
    with quiet():
        bpy.ops.render.render(animation=True)
    paths = [folder / f"f_{f:04d}.exr" for f in range(frames)]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise RuntimeError(f"Cycles did not write frames {missing}")
    return paths


def seed_for(scene_seed: int, scene_index: int, offset: int) -> int:
    """Cycles' sampling seed: a pure function of (scene seed, scene index, spec offset), in Blender's range."""
    state = np.random.SeedSequence([scene_seed, scene_index, 0xC7C1E5, offset]).generate_state(1)[0]
    return int(state) & 0x7FFFFFFF
