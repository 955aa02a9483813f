"""What a growing page cache costs the writer: CPU time to write and fsync new files, kept in the cache or dropped.

    python bench/bench_page_cache.py [--files 40] [--mb 16] [--repeats 2]

Writes ``--files`` new files of ``--mb`` MB each (a frame of every modality at 640x480 is ~16 MB), each
written and fsynced as the writer's sealing thread does, once leaving the pages in the page cache and
once dropping them after the fsync (``POSIX_FADV_DONTNEED``, what ``worldgen.writer.seal_files`` does),
alternating, and prints the CPU time (user + system, this thread) per file of each and their ratio.
Files stay on disk during a run, like a dataset's. On a VM whose memory is backed on first touch, every
page the cache grows by is a fresh page from the host; dropped pages are reused by the next file.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path


def write_all(folder: Path, n: int, data: bytes, drop: bool) -> float:
    """CPU seconds per file to write and fsync ``n`` new files (and drop their pages if ``drop``)."""
    t0 = time.thread_time()
    for k in range(n):
        with open(folder / f"f{k}", "wb", buffering=0) as f:
            f.write(data)
            os.fsync(f.fileno())
            if drop:
                os.posix_fadvise(f.fileno(), 0, 0, os.POSIX_FADV_DONTNEED)
    return (time.thread_time() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=40)
    ap.add_argument("--mb", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    data = os.urandom(args.mb << 20)
    runs: dict[bool, list[float]] = {False: [], True: []}
    for rep in range(args.repeats):
        for drop in (False, True) if rep % 2 == 0 else (True, False):
            folder = Path(tempfile.mkdtemp(prefix="worldgen-bench-pages-", dir=Path.cwd()))
            try:
                runs[drop].append(write_all(folder, args.files, data, drop))
            finally:
                shutil.rmtree(folder)
    kept, dropped = statistics.median(runs[False]), statistics.median(runs[True])
    print(f"{args.files} new files of {args.mb} MB, write + fsync, CPU per file, medians of {args.repeats}:")
    print(f"pages kept in the cache : {kept * 1e3:7.1f} ms")
    print(f"pages dropped (DONTNEED): {dropped * 1e3:7.1f} ms  (x{kept / dropped:.1f} cheaper)")


if __name__ == "__main__":
    main()
