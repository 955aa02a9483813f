"""Running a render on a Dask worker pool: one task per shard, each a pure function of (spec, shard).

The pool is an embedded ``LocalCluster`` by default, an existing cluster with ``scheduler=``,
or a batch-scheduler cluster built by dask-jobqueue from Dask's configuration. Failed tasks are
retried a bounded number of times; whatever still fails is reported with its scenes and
traceback while every other shard finishes.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from .spec import Spec
from .writer import check_target, dataset_metadata, pending_shards, prepare, shard_scenes, write_shard

JOBQUEUE_CLUSTERS = {"slurm": "SLURMCluster", "pbs": "PBSCluster", "sge": "SGECluster", "lsf": "LSFCluster"}
LOCK_FILE = ".worldgen.lock"


class JobError(RuntimeError):
    """A problem with the worker pool or the output folder; the message is one line."""


@dataclass
class Failure:
    shard: int
    scenes: list[int]
    error: str
    traceback: str


@dataclass
class RunReport:
    rendered: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    failed: list[Failure] = field(default_factory=list)


@contextlib.contextmanager
def output_lock(out: Path):
    """Refuse a second render into the same folder while one runs (the lock dies with its process)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / LOCK_FILE, "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise JobError(f"{out}: another worldgen render is writing here") from None
        yield


def jobqueue_cluster(kind: str):
    """A dask-jobqueue cluster whose queue, cores, memory and walltime come from Dask's configuration."""
    import dask_jobqueue

    try:
        return getattr(dask_jobqueue, JOBQUEUE_CLUSTERS[kind])()
    except ValueError as e:
        if "cores" in str(e) or "memory" in str(e):
            raise JobError(f"--cluster {kind}: set jobqueue.{kind}.cores and jobqueue.{kind}.memory in Dask's "
                           f"configuration (~/.config/dask/jobqueue.yaml or DASK_JOBQUEUE__{kind.upper()}__CORES=...)"
                           ) from None
        raise JobError(f"--cluster {kind}: {e}") from None


@contextlib.contextmanager
def dask_client(workers: int | None, scheduler: str | None, cluster: str | None, jobs_wanted: int):
    from distributed import Client

    if scheduler is not None:
        kwargs = {"scheduler_file": scheduler} if os.path.isfile(scheduler) else {"address": scheduler}
        try:
            client = Client(timeout="15s", **kwargs)
        except (OSError, TimeoutError) as e:
            raise JobError(f"--scheduler {scheduler}: cannot connect: {e}") from None
        with client:
            yield client
        return
    if cluster is not None:
        with jobqueue_cluster(cluster) as jq:
            jq.scale(jobs=workers or 1)
            with Client(jq) as client:
                yield client
        return
    n = max(1, min(workers or os.cpu_count() or 1, jobs_wanted))
    with local_cluster(n) as lc, Client(lc) as client:
        yield client


def local_cluster(n: int):
    """An embedded LocalCluster of ``n`` single-threaded worker processes, spawned without Dask's default
    ``MALLOC_TRIM_THRESHOLD_=65536``: setting it freezes glibc's mmap threshold at 128 kB, so every large
    NumPy temporary of the renderer is a fresh mmap, and a worker spent ~40 % more CPU time (page faults)
    than the same shard in-process (bench/bench_pipeline.py). The workers' statistical profiler (a stack
    sample every 10 ms, for the dashboard this pool does not start) is off too: ~5 % of a worker's CPU."""
    import dask
    from distributed import LocalCluster

    environ = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
               if k != "MALLOC_TRIM_THRESHOLD_"}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ, "distributed.worker.profile.enabled": False}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                            silence_logs=logging.ERROR)


def render_dataset(spec: Spec, out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
                   cluster: str | None = None, retries: int = 2, progress: bool = True, client=None) -> RunReport:
    """Render every unfinished shard of ``spec`` into ``out``; finished shards are kept (resume).

    ``client`` lets a caller supply an already connected ``distributed.Client``.
    """
    from distributed import as_completed
    from tqdm import tqdm

    out = Path(out).resolve()
    report = RunReport()
    meta = dataset_metadata(spec)
    check_target(out, meta)
    with output_lock(out):
        prepare(out, meta)
        todo = pending_shards(out, spec)
        report.skipped = sorted(set(range(len(shard_scenes(spec)))) - set(todo))
        if not todo:
            return report
        pool = contextlib.nullcontext(client) if client is not None else dask_client(workers, scheduler, cluster,
                                                                                     len(todo))
        with pool as c, tqdm(total=len(todo), unit="shard", disable=not progress, desc=spec.dataset.name) as bar:
            key = spec.sha256()[:12]
            futures = {c.submit(write_shard, spec, s, str(out), key=f"worldgen-{key}-shard-{s}", retries=retries,
                                pure=False): s for s in todo}
            for fut in as_completed(futures):
                s = futures[fut]
                if fut.status == "finished":
                    report.rendered.append(s)
                else:
                    exc = fut.exception()
                    trace = "".join(traceback.format_exception(type(exc), exc, fut.traceback()))
                    report.failed.append(Failure(s, shard_scenes(spec)[s], f"{type(exc).__name__}: {exc}", trace))
                bar.update(1)
    report.rendered.sort()
    report.failed.sort(key=lambda f: f.shard)
    return report
