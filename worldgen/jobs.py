"""Running a render on a Dask worker pool: one task per shard, each a pure function of (spec, shard).

The pool is an embedded ``LocalCluster`` by default, an existing cluster with ``scheduler=``,
or a batch-scheduler cluster built by dask-jobqueue from Dask's configuration.

Because a shard is a pure function of (spec, shard), an exception it raises would recur: it fails
once and is reported with its scenes and traceback while every other shard finishes. Only
environmental failures (``OSError``, ``MemoryError``: a full disk, a network file system) are
retried, a bounded number of times; a worker that dies is rescheduled by Dask itself. Every run
ends by removing the temp folders of shards that were interrupted.

Shards are handed out one per free worker thread: this process holds the queue and submits the next
shard when one finishes, so planning and scheduling stay lazy for any dataset size and the pool
balances itself (greedy list scheduling). Dask's own placement binds a shard to a worker before
that worker is free: a small job's tasks all at submission, a large one's two per single-threaded
worker (``worker-saturation`` 1.1), and work stealing acts only once a worker is idle; so a shard
can wait behind a long one while another worker runs out of work (pile shards vary ~2x in cost:
bench/bench_pipeline.py shows the idle share). The price is one scheduler round trip per shard:
milliseconds against seconds of rendering, and hidden: a shard's worker thread is handed on as soon as its
frames are rendered (:func:`shard_task`), and the next shard is submitted to that worker then, so it starts
while the last files of the one before are still written and fsynced.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import queue
import signal
import threading
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from .index import IndexWriter
from .spec import Spec
from .storage import RemotePath, location, remove_tree
from .writer import (
    check_target,
    clean_debris,
    damaged_shards,
    dataset_metadata,
    discard_shard,
    pending_shards,
    prepare,
    scenes_of,
    shard_count,
    write_shard,
)

JOBQUEUE_CLUSTERS = {"slurm": "SLURMCluster", "pbs": "PBSCluster", "sge": "SGECluster", "lsf": "LSFCluster"}
LOCK_FILE = ".worldgen.lock"
POLL_WORKERS = 2.0  # seconds between looks at the pool's size while it runs (workers may join a cluster)
TRANSIENT = (OSError, MemoryError)  # what a retry can fix; anything else a shard raises is deterministic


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
    repaired: dict[int, list[str]] = field(default_factory=dict)  # damaged shard -> its problems (--repair)


@contextlib.contextmanager
def output_lock(out: Path):
    """Refuse a second render into the same folder while one runs (the lock dies with its process).

    An object store offers no such lock: one render at a time per prefix is the user's to keep."""
    if isinstance(out, RemotePath):
        yield
        return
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
            raise JobError(
                f"--cluster {kind}: set jobqueue.{kind}.cores and jobqueue.{kind}.memory in Dask's "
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


# The embedded pool's own housekeeping, slowed to what a render needs: an idle 2-worker pool (profiler off)
# took 7.7 % of a core with Dask's defaults (20 ms event-loop ticks, a 500 ms system monitor, a 100 ms memory
# monitor, in each worker, nanny and the scheduler) and 1.7 % with these (bench/bench_pool_idle.py). With two
# workers on two cores, that time comes out of the shards.
QUIET_POOL = {
    "distributed.worker.profile.enabled": False,  # for the dashboard this pool does not start
    "distributed.admin.tick.interval": "1s",  # only times the event loop's lag, for warnings
    "distributed.admin.system-monitor.interval": "2s",  # CPU/memory/network history, for the dashboard
    "distributed.worker.memory.monitor-interval": "1s",  # the memory limit's check: a render's memory grows slowly
}


def local_cluster(n: int):
    """An embedded LocalCluster of ``n`` single-threaded worker processes, spawned without Dask's default
    ``MALLOC_TRIM_THRESHOLD_=65536``: setting it freezes glibc's mmap threshold at 128 kB, so every large
    NumPy temporary of the renderer is a fresh mmap, and a worker spent ~40 % more CPU time (page faults)
    than the same shard in-process (bench/bench_pipeline.py). The workers' statistical profiler (a stack
    sample every 10 ms, for the dashboard this pool does not start) is off too: ~5 % of a worker's CPU."""
    import dask
    from distributed import LocalCluster

    environ = {
        k: v
        for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
        if k != "MALLOC_TRIM_THRESHOLD_"
    }
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ, **QUIET_POOL}):
        with _sigint_ignored():  # inherited by the worker processes: Ctrl-C reaches this process alone
            return LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # any port
                silence_logs=logging.CRITICAL,
            )  # failures are reported once, by render_dataset


@contextlib.contextmanager
def _sigint_ignored():
    """Ignore SIGINT while the embedded cluster spawns its worker processes, which inherit the disposition.

    A terminal's Ctrl-C goes to the whole process group; the workers must not die mid-write with
    tracebacks of their own. This process alone handles it and closes the pool in order. (A Ctrl-C
    in the second it takes to start the pool is ignored.)
    """
    if threading.current_thread() is not threading.main_thread():  # only the main thread may set handlers
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def render_dataset(
    spec: Spec,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    cluster: str | None = None,
    retries: int = 2,
    progress: bool = True,
    client=None,
    repair: bool = False,
) -> RunReport:
    """Render every unfinished shard of ``spec`` into ``out``; finished shards are kept (resume).

    ``repair`` first hashes every finished shard and re-renders those whose manifest or files do
    not match (byte-identical to the originals), and rewrites an edited or damaged dataset.json.
    ``client`` lets a caller supply an already connected ``distributed.Client``.
    """
    from tqdm import tqdm

    out = location(out)
    out = out if isinstance(out, RemotePath) else out.resolve()
    report = RunReport()
    meta = dataset_metadata(spec)
    check_target(out, meta, repair)
    created = not out.exists()
    with output_lock(out):
        try:
            prepare(out, meta, repair)
        except BaseException:
            if created:  # nothing of this run may stay behind (e.g. a full disk before dataset.json)
                remove_tree(out)
            raise
        index = IndexWriter(out, meta)
        try:
            if repair:
                report.repaired = damaged_shards(out, spec)
                for s in report.repaired:
                    discard_shard(out, s)
            todo = pending_shards(out, spec)
            report.skipped = sorted(set(range(shard_count(spec))) - set(todo))
            if todo:
                pool = (
                    contextlib.nullcontext(client)
                    if client is not None
                    else dask_client(workers, scheduler, cluster, len(todo))
                )
                with (
                    pool as c,
                    tqdm(total=len(todo), unit="shard", disable=not progress, desc=spec.dataset.name) as bar,
                ):
                    _run(c, spec, out, todo, retries, bar, report, index)
            index.finish(report.skipped + report.rendered)
        finally:
            with contextlib.suppress(OSError):  # interrupted: keep the rows of the shards that did finish (the
                index.flush()  # index is an accelerator; failing to write it loses nothing)
            if not isinstance(out, RemotePath):  # remote debris waits for the next run's start: a cancelled
                clean_debris(out)  # task may still be uploading, and must not lose files under it
    report.rendered.sort()
    report.failed.sort(key=lambda f: f.shard)
    return report


def shard_task(spec: Spec, shard: int, out: str, topic: str) -> dict:
    """:func:`worldgen.writer.write_shard` as a pool task. Once the shard's frames are rendered, only the wait
    for its last files is left (the last seal, the fsyncs, the manifest: ~3 % of a pile shard, mostly I/O
    wait): the task then leaves its worker's thread pool (Dask's ``secede``) and logs its key and worker on
    ``topic``, so that :func:`_run` submits the next shard to this worker at once (it renders on a new thread;
    Cycles too, whose bpy calls all go to the process's one Blender thread)."""
    from distributed import get_worker, secede
    from distributed.worker import thread_state

    def rendered() -> None:
        secede()
        worker = get_worker()
        worker.log_event(topic, {"key": thread_state.key, "worker": worker.address})

    return write_shard(spec, shard, out, rendered)


def _run(c, spec: Spec, out: Path, todo: list[int], retries: int, bar, report: RunReport, index: IndexWriter) -> None:
    """Keep one rendering shard task per worker thread in flight; retry only TRANSIENT errors, up to ``retries``
    times. Each finished shard's manifest (the task's result) goes to the index."""
    key = spec.sha256()[:12]
    # this run's alone, on a shared scheduler, which keeps a topic's last events (Dask's low-level-log-length,
    # 1,000 by default: ~0.4 MB a run)
    topic = f"worldgen-{key}-{uuid.uuid4().hex[:8]}-rendered"
    pending = iter(todo)
    attempts: dict[int, int] = {}
    futures = {}
    by_key = {}  # task key -> its future, for shard_task's events
    writing: set = set()  # futures past their rendering (their worker thread is free): shard ends, I/O mostly
    finished: queue.Queue = queue.Queue()  # futures as they finish, and shard_task's events (Dask's threads)

    def submit(s: int, worker: str | None = None) -> None:
        attempts[s] = attempts.get(s, 0) + 1
        fut = c.submit(
            shard_task,
            spec,
            s,
            str(out),
            topic,
            key=f"worldgen-{key}-shard-{s}-try-{attempts[s]}",
            pure=False,
            workers=worker,  # the worker that freed the thread, or the one it goes to if that one has left
            allow_other_workers=worker is not None,
        )
        futures[fut] = s
        by_key[fut.key] = fut
        fut.add_done_callback(finished.put)

    def top_up(worker: str | None = None) -> bool:
        """Submit shards until every worker thread renders one (one while the pool has no worker yet); the first
        to ``worker``, whose thread has just been freed."""
        slots = max(1, sum(c.nthreads().values()))
        while len(futures) - len(writing) < slots:
            s = next(pending, None)
            if s is None:
                return False
            submit(s, worker)
            worker = None
        return True

    c.subscribe_topic(topic, lambda event: finished.put(event[1]))
    try:
        more = top_up()
        while futures:
            try:
                fut = finished.get(timeout=POLL_WORKERS)
            except queue.Empty:
                more = more and top_up()
                continue
            if isinstance(fut, dict):  # a shard's frames are rendered: its worker takes the next one
                done = by_key.get(fut["key"])
                if done is not None and not done.done():
                    writing.add(done)
                    more = more and top_up(fut["worker"])
                continue
            s = futures.pop(fut)
            writing.discard(fut)
            by_key.pop(fut.key, None)
            if fut.status == "finished":
                report.rendered.append(s)
                index.add(s, fut.result())
            else:
                exc = fut.exception()
                if isinstance(exc, TRANSIENT) and attempts[s] <= retries:
                    submit(s)
                    continue
                trace = "".join(traceback.format_exception(type(exc), exc, fut.traceback()))
                report.failed.append(Failure(s, scenes_of(spec, s), f"{type(exc).__name__}: {exc}", trace))
            bar.update(1)
            fut.release()
            more = more and top_up()
    except BaseException:
        c.cancel(list(futures))  # an interrupted run leaves nothing queued on a shared scheduler
        raise
    finally:
        if c.status == "running":  # a client closed under the run (the pool died) has no subscription left
            c.unsubscribe_topic(topic)
