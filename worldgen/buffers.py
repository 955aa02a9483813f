"""Reusable page-aligned byte buffers for the files of the frames in flight.

Why: an uncompressed frame is ~18 MB of EXR bytes at 640x480, and a fresh array of that size is fresh pages.
On a VM whose memory is backed on first touch, faulting them in costs more than the copy that fills them
(encoding a 640x480 pile frame took 9.5 ms of CPU with reused buffers against 13.6 ms with fresh arrays,
medians of 20 interleaved; ``bench/bench_page_cache.py`` shows the same effect for the page cache). The
frames of a shard have the same files, so after the first frame every file is laid out in a buffer that is
already mapped.

A buffer is taken by the rendering thread (:meth:`PageBuffers.take`) and given back by the sealing thread once
its file is written and hashed (:meth:`PageBuffers.give`); a buffer is never handed out twice while it is out.
Page alignment is what ``O_DIRECT`` writes need.
"""

from __future__ import annotations

import mmap
import threading

import numpy as np

PAGE = mmap.PAGESIZE


class PageBuffers:
    """A free list of anonymous mmaps by page count, thread-safe, keeping at most ``max_free_bytes`` idle."""

    def __init__(self, max_free_bytes: int = 256 << 20):
        self.max_free_bytes = max_free_bytes
        self._free: dict[int, list[mmap.mmap]] = {}
        self._free_bytes = 0
        self._out: dict[int, mmap.mmap] = {}  # id of the handed-out array -> its mapping
        self._lock = threading.Lock()

    def take(self, nbytes: int) -> np.ndarray:
        """A uint8 array of ``nbytes`` at the start of a page-aligned mapping (contents undefined)."""
        pages = max(1, -(-nbytes // PAGE))
        with self._lock:
            spare = self._free.get(pages)
            if spare:
                m = spare.pop()
                self._free_bytes -= pages * PAGE
            else:
                m = mmap.mmap(-1, pages * PAGE)
                if hasattr(mmap, "MADV_HUGEPAGE"):  # as NumPy asks for its large arrays: fewer TLB misses
                    m.madvise(mmap.MADV_HUGEPAGE)
            array = np.frombuffer(m, np.uint8, count=nbytes)
            self._out[id(array)] = m
        return array

    def give(self, array: np.ndarray) -> None:
        """Take back an array :meth:`take` handed out (its bytes are no longer needed)."""
        with self._lock:
            m = self._out.pop(id(array), None)
            if m is None:
                raise ValueError("PageBuffers.give: this array was not handed out by this pool (or was given back)")
            if self._free_bytes + len(m) <= self.max_free_bytes:
                self._free.setdefault(len(m) // PAGE, []).append(m)
                self._free_bytes += len(m)

    @property
    def out(self) -> int:
        """How many buffers are handed out now."""
        with self._lock:
            return len(self._out)
