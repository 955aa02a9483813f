"""The Blender process: one Blender thread, lazy import, per-task reset, quiet rendering into a private folder,
memory, a clean exit.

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
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")
_LOCK = threading.Lock()
_THREAD: list[ThreadPoolExecutor] = []  # the process's Blender thread, started by the first call of blender()
_IDENT: list[int] = []  # that thread's ident, once it runs
_EXITED: list[bool] = []


def blender(fn: Callable[..., T], *args: Any) -> T:
    """``fn(bpy, *args)`` run on this process's Blender thread; its result, or its exception raised here.

    bpy 5.0.1 must be driven from one thread per process: from a second one it segfaults or hangs
    (tests/test_cycles.py). So every bpy call of WorldGen goes through here, from any thread — a Dask
    worker's several task threads, a shard's next thread after it handed its own on (worldgen.jobs), the
    main thread of a script — and two callers' work runs one after the other (a Cycles render uses every core
    itself). ``fn`` must finish its use of bpy before it returns: it gets the one Blender of the process,
    and the next caller resets it. bpy is imported on that thread, so nothing else in the process may import it
    first (a one-line error then).
    """
    with _LOCK:
        if _EXITED:
            raise RuntimeError("render.renderer = 'cycles': Blender has exited with the interpreter")
        if not _THREAD:
            if "bpy" in sys.modules:  # Blender started on the thread that imported it: that one alone may drive it
                raise RuntimeError(
                    "render.renderer = 'cycles': bpy was imported before WorldGen's first Cycles render, and Blender "
                    "must be driven from the thread that imported it; let worldgen.renderers.cycles.process.blender "
                    "import it (run bpy code through it)"
                )
            _THREAD.append(ThreadPoolExecutor(1, "worldgen-blender", lambda: _IDENT.append(threading.get_ident())))
            threading._register_atexit(_exit_blender)  # type: ignore[attr-defined]  # before threads are joined
        thread = _THREAD[0]
    if threading.get_ident() in _IDENT:  # fn calling blender() again: it runs on the Blender thread already
        return fn(_import_bpy(), *args)
    return thread.submit(lambda: fn(_import_bpy(), *args)).result()


def _exit_blender() -> None:
    """Blender's exit, on its own thread, as the interpreter exits (before it joins the Blender thread).

    Blender exits when the module's ``_bpy_detect_exit_singleton`` capsule is freed, after the
    ``addon_utils.disable_all`` it registered with atexit has run; left to the interpreter, both happen on
    the main thread, and with Blender started on another thread its exit segfaults there (in
    ``ED_screen_exit``: a Dask worker or a script exited with rc 139 after all its work was done). Here they
    run in that order on the Blender thread, and atexit forgets the first.
    """
    with _LOCK:
        _EXITED.append(True)
    if "bpy" not in sys.modules:  # the thread started, Blender never did (the import failed)
        return

    def leave() -> None:
        import atexit

        import _bpy  # type: ignore[import-not-found]
        import addon_utils  # type: ignore[import-not-found]  # Blender's script modules, on sys.path now

        atexit.unregister(addon_utils.disable_all)
        addon_utils.disable_all()
        for module in (_bpy, sys.modules["bpy"].types):
            module.__dict__.pop("_bpy_detect_exit_singleton", None)  # the last references: Blender exits here

    try:
        _THREAD[0].submit(leave).result()
    except Exception:  # another bpy than 5.0.1's layout: its exit is left to the interpreter, as before
        pass


def _import_bpy():
    """bpy, imported on first use (it is heavy and only the Cycles path needs it), on the Blender thread.

    Importing bpy appends Blender's script folders to ``sys.path``; one of them holds a pure-Python
    ``bpy`` package. A process spawned from one that imported bpy (a Dask worker started by a test
    or a notebook) inherits that ``sys.path``, and its own ``import bpy`` would find the script
    package instead of the extension module ("No module named '_bpy'"). Those entries are dropped
    before the first import; bpy adds them back.
    """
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
