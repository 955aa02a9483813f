"""Opening and listing a dataset of many shards: format v3 (dataset.json describes the shard plan) against
v2 (dataset.json lists every shard), and with the shard index against without it (every manifest read).

Synthetic datasets of 10^3 ... 10^6 shards (one sample each, the index a render would write; no image
files, which opening never touches) are opened with ``WorldGenDataset`` and listed with ``worldgen
inspect``. Up to ``--manifests-max`` shards every shard also gets its sealed manifest (needed by the
no-index baseline, timed up to ``--baseline-max``); above it only the index and dataset.json are written
(opening and listing read no manifest when the index lists every shard). The v2 baseline is the same
folder with a v2 dataset.json (the same content, every shard listed), swapped in and out in the same
process, interleaved with the v3 runs (the machine is shared). Medians of ``--repeats`` runs; the last
columns are dataset.json's parse and seal check alone, v3 and v2.

    python bench/bench_index.py [--sizes 1000 10000 100000 1000000] [--repeats 3]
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
from functools import partial
from pathlib import Path

import numpy as np

from worldgen import index as wi
from worldgen.cli.main import main
from worldgen.data import WorldGenDataset
from worldgen.format import (
    DATASET_FILE,
    MANIFEST_FILE,
    SHARD_VERSION,
    SHARDS_DIR,
    load_dataset_json,
    plan_of,
    seal_json,
    shard_name,
)
from worldgen.spec import validate_data
from worldgen.writer import dataset_metadata

SPEC = Path(__file__).resolve().parents[1] / "tests" / "conftest.py"


def tiny_spec(scenes: int):
    import sys

    sys.path.insert(0, str(SPEC.parent))
    from conftest import TINY

    data = tomllib.loads(TINY)
    data["dataset"].update(scenes=scenes, frames=1)
    return validate_data(data, "tiny.toml")


def synthetic(root: Path, n: int, manifests: bool) -> tuple[Path, bytes, bytes]:
    """A dataset folder of ``n`` finished one-sample shards with its index; (root, v3 and v2 dataset.json bytes)."""
    meta = dataset_metadata(tiny_spec(n))
    root.mkdir(parents=True)
    v3 = json.dumps(seal_json(meta), sort_keys=True).encode()
    v2_meta = {k: v for k, v in meta.items() if k != "shard_plan"}
    v2_meta.update(format_version=2, shards=list(plan_of(meta).entries()))
    v2 = json.dumps(seal_json(v2_meta), sort_keys=True).encode()
    (root / DATASET_FILE).write_bytes(v3)
    if not manifests:  # the index a render leaves, written directly (no shard folder is read)
        k = np.arange(n, dtype=np.int64)
        wi.write_segment(
            root,
            wi.Index(
                k, (k + 1).astype(np.uint64), np.ones(n, np.int64), k, np.zeros(n, np.int16), np.zeros(n, np.int64)
            ),
        )
        return root, v3, v2
    eye = np.eye(4).tolist()
    for k in range(n):
        folder = root / SHARDS_DIR / shard_name(k)
        folder.mkdir(parents=True)
        stem = f"{k:06d}-cam0-0000"
        manifest = seal_json(
            {
                "format_version": SHARD_VERSION,
                "shard": shard_name(k),
                "scenes": [k],
                "spec_sha256": meta["spec_sha256"],
                "samples": [
                    {
                        "scene": k,
                        "camera": "cam0",
                        "frame": 0,
                        "files": [f"{stem}.npz", f"{stem}.depth.exr"],
                        "metadata": {
                            "timestamp": 0.0,
                            "K": np.eye(3).tolist(),
                            "camera_to_world": eye,
                            "world_to_camera": eye,
                        },
                    }
                ],
                "files": {
                    f"{stem}.npz": {"sha256": "0" * 64, "bytes": 1},
                    f"{stem}.depth.exr": {"sha256": "0" * 64, "bytes": 1},
                },
            }
        )
        (folder / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    wi.rebuild(root, meta)
    return root, v3, v2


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


def main_bench() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000, 1000000])
    ap.add_argument("--manifests-max", type=int, default=100000, help="largest size written with manifests")
    ap.add_argument("--baseline-max", type=int, default=10000, help="largest size timed without the index")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-index-"))
    try:
        print(
            f"{'shards':>8} {'open v3':>9} {'list v3':>9} {'open v2':>9} {'list v2':>9} {'open ratio':>10} "
            f"{'list ratio':>10} {'open no-index':>14} {'json v3':>9} {'json v2':>9}"
        )
        for n in args.sizes:
            t = time.perf_counter()
            root, v3, v2 = synthetic(tmp / f"ds{n}", n, manifests=n <= args.manifests_max)
            build = time.perf_counter() - t
            times: dict[str, list[float]] = {k: [] for k in ("o3", "l3", "o2", "l2", "j3", "j2", "none")}
            for _ in range(args.repeats):  # interleaved: the machine is shared
                for version, data in (("3", v3), ("2", v2)):
                    (root / DATASET_FILE).write_bytes(data)
                    times["j" + version].append(timed(partial(load_dataset_json, root)))  # parse + seal check
                    times["o" + version].append(timed(partial(open_loader, root)))
                    times["l" + version].append(timed(partial(list_inspect, root)))
                (root / DATASET_FILE).write_bytes(v3)
                if n <= min(args.baseline_max, args.manifests_max):
                    with without_index(root):
                        times["none"].append(timed(partial(open_loader, root)))
            m = {k: statistics.median(v) if v else float("nan") for k, v in times.items()}
            none = f"{m['none']:>13.3f}s" if times["none"] else f"{'-':>14}"
            print(
                f"{n:>8} {m['o3']:>8.3f}s {m['l3']:>8.3f}s {m['o2']:>8.3f}s {m['l2']:>8.3f}s "
                f"{m['o2'] / m['o3']:>9.1f}x {m['l2'] / m['l3']:>9.1f}x {none} {m['j3']:>8.3f}s {m['j2']:>8.3f}s"
            )
            print(
                f"         (synthetic dataset written in {build:.1f} s, "
                f"{'with' if n <= args.manifests_max else 'without'} manifests)"
            )
            shutil.rmtree(root)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main_bench()
