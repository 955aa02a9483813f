"""What an idle embedded pool costs: CPU time of its two workers and of this process (scheduler, nannies,
client) while no shard runs, with Dask's default housekeeping and with ``worldgen.jobs.QUIET_POOL``.

    python bench/bench_pool_idle.py [--seconds 10]

On two cores, whatever the pool spends on itself while shards render comes out of the shards; the
printed shares are of one core.
"""

from __future__ import annotations

import argparse
import time

import dask
from bench_pipeline import cpu_seconds  # bench/ is on the path of a bench script (and of its pool's workers)
from distributed import Client

from worldgen import jobs


def idle_share(seconds: float) -> tuple[float, float]:
    """(workers, this process) CPU seconds per second of an idle 2-worker embedded pool."""
    with jobs.local_cluster(2) as lc, Client(lc) as c:
        time.sleep(2)  # start-up done
        w0, m0, t0 = sum(c.run(cpu_seconds).values()), cpu_seconds(), time.perf_counter()
        time.sleep(seconds)
        w1, m1, t1 = sum(c.run(cpu_seconds).values()), cpu_seconds(), time.perf_counter()
    return (w1 - w0) / (t1 - t0), (m1 - m0) / (t1 - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    quiet = jobs.QUIET_POOL
    defaults = {k: dask.config.get(k) for k in quiet if k != "distributed.worker.profile.enabled"}
    try:  # Dask's defaults (the profiler stays off: it is off in both)
        jobs.QUIET_POOL = {"distributed.worker.profile.enabled": False, **defaults}
        base = idle_share(args.seconds)
    finally:
        jobs.QUIET_POOL = quiet
    tuned = idle_share(args.seconds)
    for name, (w, m) in (("Dask defaults", base), ("QUIET_POOL", tuned)):
        print(f"{name:14s}: workers {w:6.2%} of a core, this process {m:6.2%}, together {w + m:6.2%}")
    print(f"QUIET_POOL / defaults: x{sum(tuned) / sum(base):.2f}")


if __name__ == "__main__":
    main()
