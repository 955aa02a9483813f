"""Opening and listing a dataset of many shards: with the shard index, and without it (every manifest read).

Synthetic datasets of 10^3, 10^4 and 10^5 shards (one sample each, sealed manifests, dataset.json
listing every shard, the index a render would write; no image files, which opening never touches) are
opened with ``WorldGenDataset`` and listed with ``worldgen inspect``. The no-index fallback is timed at
10^3 and 10^4 in the same process, interleaved with the index runs, as the baseline. Medians of
``--repeats`` runs. 10^6 shards exceed the format's 100,000-shard limit on dataset.json, so the last
line times the index part alone (load_index + the sample table) at 10^6 rows. The last column is
dataset.json's parse and seal check alone, which both opening and listing pay: at 10^5 shards it is
nearly all of the time.

    python bench/bench_index.py [--sizes 1000 10000 100000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import statistics
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from worldgen import index as wi
from worldgen.cli.main import main
from worldgen.data import WorldGenDataset, _sample_keys
from worldgen.format import DATASET_FILE, MANIFEST_FILE, SHARDS_DIR, load_dataset_json, seal_json, shard_name
from worldgen.spec import validate_data
from worldgen.writer import dataset_metadata

SPEC = Path(__file__).resolve().parents[1] / "tests" / "conftest.py"


def tiny_spec():
    import sys

    sys.path.insert(0, str(SPEC.parent))
    from conftest import TINY

    data = tomllib.loads(TINY)
    data["dataset"].update(scenes=1, frames=1)
    return validate_data(data, "tiny.toml")


def synthetic(root: Path, n: int) -> Path:
    """A dataset folder of ``n`` finished one-sample shards, with its index."""
    meta = dataset_metadata(tiny_spec())
    meta["shards"] = [{"id": shard_name(k), "scenes": [k], "samples": 1} for k in range(n)]
    root.mkdir(parents=True)
    (root / DATASET_FILE).write_text(json.dumps(seal_json(meta), sort_keys=True))
    eye = np.eye(4).tolist()
    for k in range(n):
        folder = root / SHARDS_DIR / shard_name(k)
        folder.mkdir(parents=True)
        stem = f"{k:06d}-cam0-0000"
        manifest = seal_json({"format_version": 2, "shard": shard_name(k), "scenes": [k], "spec_sha256":
                              meta["spec_sha256"], "samples": [{"scene": k, "camera": "cam0", "frame": 0, "files": [
                                  f"{stem}.npz", f"{stem}.depth.exr"], "metadata": {
                                  "timestamp": 0.0, "K": np.eye(3).tolist(), "camera_to_world": eye,
                                  "world_to_camera": eye}}],
                              "files": {f"{stem}.npz": {"sha256": "0" * 64, "bytes": 1},
                                        f"{stem}.depth.exr": {"sha256": "0" * 64, "bytes": 1}}})
        (folder / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    wi.rebuild(root, meta)
    return root


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def open_loader(root: Path) -> None:
    assert len(WorldGenDataset(root, ["depth"])) > 0


def list_inspect(root: Path) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["inspect", str(root)]) == 0


@contextlib.contextmanager
def without_index(root: Path):
    hidden = root / ".index-hidden"
    (root / wi.INDEX_DIR).rename(hidden)
    try:
        yield
    finally:
        hidden.rename(root / wi.INDEX_DIR)


def index_only(n: int, repeats: int) -> float:
    """load_index + the loader's sorted sample table for ``n`` one-sample shards (no dataset.json)."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rows = wi.Index(np.arange(n, dtype=np.int64), np.zeros(n, np.uint64), np.ones(n, np.int64),
                        np.arange(n, dtype=np.int64), np.zeros(n, np.int16), np.zeros(n, np.int64))
        wi.write_segment(root, rows)
        meta = {"spec_sha256": "x" * 64, "shards": range(n), "cameras": [{"name": "cam0"}]}

        def run():  # what ShardReader does with the index: load it, map rows to shards, check the order
            t = wi.load_index(root, meta)
            np.repeat(t.shards, t.counts)
            keys = _sample_keys(t.scenes, t.cameras, t.frames, 1, int(t.frames.max()) + 1)
            assert not np.any(keys[1:] < keys[:-1])
        return statistics.median(timed(run) for _ in range(repeats))


def main_bench() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--baseline-max", type=int, default=10000, help="largest size timed without the index")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-index-"))
    try:
        print(f"{'shards':>8} {'open (index)':>13} {'list (index)':>13} {'open (none)':>12} {'list (none)':>12} "
              f"{'open ratio':>10} {'list ratio':>10} {'of which dataset.json':>22}")
        for n in args.sizes:
            t = time.perf_counter()
            root = synthetic(tmp / f"ds{n}", n)
            build = time.perf_counter() - t
            fast_open, fast_list, slow_open, slow_list, meta = [], [], [], [], []
            for _ in range(args.repeats):  # interleaved: the machine is shared
                meta.append(timed(lambda: load_dataset_json(root)))  # parse + seal check: read by both
                fast_open.append(timed(lambda: open_loader(root)))
                fast_list.append(timed(lambda: list_inspect(root)))
                if n <= args.baseline_max:
                    with without_index(root):
                        slow_open.append(timed(lambda: open_loader(root)))
                        slow_list.append(timed(lambda: list_inspect(root)))
            fo, fl, dj = statistics.median(fast_open), statistics.median(fast_list), statistics.median(meta)
            if slow_open:
                so, sl = statistics.median(slow_open), statistics.median(slow_list)
                print(f"{n:>8} {fo:>12.3f}s {fl:>12.3f}s {so:>11.3f}s {sl:>11.3f}s {so / fo:>9.1f}x {sl / fl:>9.1f}x "
                      f"{dj:>21.3f}s")
            else:
                print(f"{n:>8} {fo:>12.3f}s {fl:>12.3f}s {'-':>12} {'-':>12} {'-':>10} {'-':>10} {dj:>21.3f}s")
            print(f"         (synthetic dataset written in {build:.1f} s)")
            shutil.rmtree(root)
        print(f"index part alone at 10^6 shards: {index_only(10 ** 6, args.repeats):.3f}s "
              f"(load_index + the loader's row table and order check)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main_bench()
