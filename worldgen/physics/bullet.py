"""pybullet, imported on first use, with its C-level "build time" banner kept off stderr.

pybullet prints the banner on the process's file descriptor 2 when its module initialises. Hiding it
means pointing fd 2 at /dev/null, which hides every other thread's stderr too; so that happens
only for the length of the import (:func:`stderr_silenced`), and only when a simulation first needs
Bullet, never as a side effect of importing :mod:`worldgen.physics`.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from types import ModuleType


@contextmanager
def stderr_silenced():
    """File descriptor 2 points at /dev/null inside the block and is restored after it, whatever happens."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


class _Pybullet:
    """Stands for the pybullet module; the first attribute looked up imports it (quietly)."""

    def __getattr__(self, name: str):
        module = load()
        self.__dict__.update(vars(module))  # later look-ups are plain attribute hits
        return getattr(module, name)


def load() -> ModuleType:
    """The pybullet module (imported now if it was not yet)."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with stderr_silenced():
        import pybullet
    return pybullet


pb = _Pybullet()
