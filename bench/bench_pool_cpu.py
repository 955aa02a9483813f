"""Who uses the machine while a one- and a two-worker pool render the same shards: every process's CPU time.

    python bench/bench_pool_cpu.py [--scenes 16] [--resolution 640x480] [--repeats 2]

For each repeat, a one-worker and a two-worker embedded pool (``worldgen.jobs.local_cluster``) render the
shipped pile spec, alternating. Around each render the CPU time of every process is read from ``/proc``
(Linux) and grouped: the workers, this process (the client and the scheduler of an embedded pool), other
Python processes (the nannies) and kernel threads; the machine's idle and iowait come from ``/proc/stat``. It
prints the two-worker speed-up and where the two cores went: if the workers' CPU time is the same with one and
two workers and nothing else takes the cores, what keeps the speed-up from x2 is idle time (the tail of the
last shards) and iowait (a worker waiting for the disk). The speed-up is then taken apart exactly: two times the
share of the two cores the two workers used, times the workers' CPU time with one over two, over the cores the
one worker used (more than one: its sealing thread and its shard ends overlap its rendering on the idle core).
Run it on an idle machine.
"""

from __future__ import annotations

import os

for _key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_key, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from bench_pipeline import machine_seconds  # noqa: E402  (bench/ is on the path of a bench script)
from distributed import Client  # noqa: E402

from worldgen.jobs import local_cluster, render_dataset  # noqa: E402
from worldgen.spec import load_spec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")
GROUPS = ("workers", "client + scheduler", "nannies, other Python", "kernel threads", "other")


def process_seconds() -> dict[int, tuple[str, int, float]]:
    """pid -> (name, parent pid, user + system seconds so far) of every process now running."""
    out = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as f:
                stat = f.read()
        except OSError:
            continue  # exited meanwhile
        name, rest = stat[stat.index("(") + 1 : stat.rindex(")")], stat[stat.rindex(")") + 2 :].split()
        out[int(pid)] = (name, int(rest[1]), (int(rest[11]) + int(rest[12])) / TICK)
    return out


def group_of(pid: int, name: str, ppid: int, workers: set[int]) -> str:
    if pid in workers:
        return "workers"
    if pid == os.getpid():
        return "client + scheduler"
    if name.startswith("python"):
        return "nannies, other Python"
    return "kernel threads" if 2 in (pid, ppid) else "other"


def measure(spec, warm, workers: int, tmp: Path) -> dict[str, float]:
    """Wall seconds, CPU seconds per group and the machine's idle/iowait seconds of one render (after ``warm``:
    imports, assets and caches are start-up, not rendering)."""
    with local_cluster(workers) as cluster, Client(cluster) as client:
        render_dataset(warm, tmp / f"warm-{workers}", progress=False, client=client)
        pids = set(client.run(os.getpid).values())
        p0, m0, t0 = process_seconds(), machine_seconds(), time.perf_counter()
        render_dataset(spec, tmp / f"out-{workers}", progress=False, client=client)
        p1, m1, wall = process_seconds(), machine_seconds(), time.perf_counter() - t0
    out = dict.fromkeys(GROUPS, 0.0) | {"wall": wall, **{k: m1[k] - m0[k] for k in m0}}
    for pid, (name, ppid, seconds) in p1.items():
        if pid in p0:
            out[group_of(pid, name, ppid, pids)] += seconds - p0[pid][2]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=16)
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    w, h = map(int, args.resolution.split("x"))
    size = [f"camera.resolution=[{w},{h}]"]
    spec = load_spec(ROOT / "scenespecs" / "pile.toml", [f"dataset.scenes={args.scenes}", *size])
    warm = load_spec(ROOT / "scenespecs" / "pile.toml", ["dataset.scenes=2", "dataset.frames=1", *size])
    runs: dict[int, list[dict]] = {1: [], 2: []}
    for rep in range(args.repeats):
        for workers in (1, 2) if rep % 2 == 0 else (2, 1):
            with tempfile.TemporaryDirectory(prefix="worldgen-bench-") as tmp:
                runs[workers].append(measure(spec, warm, workers, Path(tmp)))
    print(f"pile.toml, {args.scenes} shards at {w}x{h}; medians of {args.repeats}; core-seconds of the render:")
    for workers, rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        parts = ", ".join(f"{k} {med[k]:.2f}" for k in GROUPS)
        print(
            f"{workers} worker(s): wall {med['wall']:.2f} s ({2 * med['wall']:.1f} core-s on 2 cores); {parts}; "
            f"machine idle {med['idle']:.2f}, iowait {med['iowait']:.2f}"
        )
    speedup = statistics.median(a["wall"] / b["wall"] for a, b in zip(runs[1], runs[2]))
    print(f"two workers over one: x{speedup:.2f}")
    # wall1 / wall2 = (cpu1 / cores1) / (cpu2 / (2 eff2)) = 2 eff2 (cpu1 / cpu2) / cores1, per repeat
    cores1 = statistics.median(r["workers"] / r["wall"] for r in runs[1])
    eff2 = statistics.median(r["workers"] / (2 * r["wall"]) for r in runs[2])
    work = statistics.median(a["workers"] / b["workers"] for a, b in zip(runs[1], runs[2]))
    print(
        f"  = 2 x {eff2:.3f} (the share of two cores the two workers used) x {work:.3f} (the workers' CPU time, "
        f"one over two) / {cores1:.3f} (the cores the one worker used: its sealing thread and shard ends run "
        f"beside its rendering, on the core it leaves idle); medians of each"
    )


if __name__ == "__main__":
    main()
