"""What the page cache costs the writer: CPU time to write and fsync new files through the cache (pages kept or
dropped) or around it (``O_DIRECT``).

    python bench/bench_page_cache.py [--files 40] [--mb 16] [--repeats 2]

Writes ``--files`` new files of ``--mb`` MB each (a frame of every modality at 640x480 is ~16 MB), each
written and fsynced as the writer's sealing thread does, alternating three ways: a plain write leaving the
pages in the page cache; a plain write dropping them after the fsync (``POSIX_FADV_DONTNEED``); and
``worldgen.writer.create_file`` from a page-aligned buffer (``O_DIRECT`` for the whole pages, what
``seal_files`` does with the writer's buffers), then fsync and DONTNEED. Prints the CPU time (user + system,
this thread) per file of each, and the ratios. Files stay on disk during a run, like a dataset's. On a VM
whose memory is backed on first touch, every page the cache grows by is a fresh page from the host; dropped
pages are reused by the next file.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from worldgen import writer
from worldgen.buffers import PageBuffers


def write_all(folder: Path, n: int, data: memoryview, how: str) -> float:
    """CPU seconds per file to write and fsync ``n`` new files ``how`` (kept, dropped, direct)."""
    t0 = time.thread_time()
    for k in range(n):
        if how == "direct":
            fd = writer.create_file(folder / f"f{k}", data)
        else:
            fd = os.open(folder / f"f{k}", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.write(fd, data)
        os.fsync(fd)
        if how != "kept":
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        os.close(fd)
    return (time.thread_time() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=40)
    ap.add_argument("--mb", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    size = (args.mb << 20) + 1000  # not a whole number of pages, like the EXR files
    data = PageBuffers().take(size)
    data[:] = np.frombuffer(os.urandom(size), np.uint8)
    hows = ["kept", "dropped", "direct"]
    runs: dict[str, list[float]] = {how: [] for how in hows}
    for rep in range(args.repeats):
        for how in hows if rep % 2 == 0 else hows[::-1]:
            folder = Path(tempfile.mkdtemp(prefix="worldgen-bench-pages-", dir=Path.cwd()))
            try:
                runs[how].append(write_all(folder, args.files, memoryview(data), how))
            finally:
                shutil.rmtree(folder)
    kept, dropped, direct = (statistics.median(runs[how]) for how in hows)
    print(f"{args.files} new files of {args.mb} MB, write + fsync, CPU per file, medians of {args.repeats}:")
    print(f"pages kept in the cache     : {kept * 1e3:7.1f} ms")
    print(f"pages dropped (DONTNEED)    : {dropped * 1e3:7.1f} ms  (x{kept / dropped:.1f} cheaper than kept)")
    print(f"O_DIRECT (writer.create_file): {direct * 1e3:6.1f} ms  (x{dropped / direct:.2f} cheaper than dropped)")


if __name__ == "__main__":
    main()
