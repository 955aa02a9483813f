"""Pipeline benchmark: what writing a dataset costs on top of rendering it, and the pool's speed-up.

    python bench/bench_pipeline.py [--scenes 16] [--resolution 640x480] [--compression none] [--repeats 2]

Every figure is a ratio against a baseline measured in the same process, medians over
``--repeats`` alternating runs (cluster start-up excluded: it is paid once per render command):

- in-process: generation + rendering only, no files, no Dask (the baseline);
- in-process + files: ``write_shard`` for every shard in this process (render, encode, hash,
  fsync, publish), without Dask: its ratio to the baseline is the cost of writing;
- pool, 1 worker / 2 workers: ``render_dataset`` on a LocalCluster: pool 1 / in-process + files is
  the cost of Dask (task and result transfer), pool 1 / pool 2 the speed-up, taken apart from
  Dask's task stream into the shards' own slow-down when two run at once (their summed time on the
  workers' threads, pool 2 / pool 1: memory bandwidth, the disk, other jobs) and the time a worker of
  pool 2 sat idle (load balance), next to the best any schedule of the measured shards could do (the
  most even split of their times in two);
- CPU time (user + system, of this process or summed over the workers) of the same runs, as
  ratios: other jobs on a shared machine stretch wall time but not the CPU time the work needs;
- the machine's idle and iowait share during the two-worker runs: time no worker could use, by the load
  balance (idle) or because a worker waited for the disk (iowait: a shard's end waits for its fsyncs, hidden
  behind the next shard's rendering but for the last shards);
- a per-frame breakdown of the writing: encoding (EXR + NPZ, in the rendering thread), sealing (write,
  blake3, in the writer's sealing thread: its wall and CPU time) and the fsyncs (at the shard's end), as
  shares of one frame's render time.

The default is 16 scenes (one shard each), not the spec's 4: a pile scene's cost varies about 2x
with the objects' settling time, and the best split of 4 measured shards in two allowed ~x1.85, so
with 4 the speed-up measured the luck of 4 draws rather than the pool (which ends, at worst, with
one shard running alone).

The speed-up needs an idle machine, which is why the load average is printed before and after.
Linux shares CPU time between sessions (``sched_autogroup``), not processes: while other sessions
keep the cores busy this whole benchmark, both workers included, gets one session's share, and
two workers over one tends to x1 whatever the pool does. The CPU-time ratios, the idle share and
the best split do not depend on that.
"""

from __future__ import annotations

import os

# The in-process baseline runs under the thread limits Dask gives its worker processes (one thread
# per BLAS/OpenMP pool), so that the ratios compare the same single-core work.
for _key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_key, "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from distributed import Client, get_task_stream  # noqa: E402

from worldgen import writer  # noqa: E402
from worldgen.generators import generate_scene  # noqa: E402
from worldgen.jobs import local_cluster, render_dataset  # noqa: E402
from worldgen.pipeline import Sample  # noqa: E402
from worldgen.renderers import make_renderer  # noqa: E402
from worldgen.spec import load_spec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def cpu_seconds() -> float:
    """User + system CPU time of this process so far (all its threads)."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def load_average() -> str:
    """The 1, 5 and 15 minute load averages, as ``uptime`` prints them."""
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def machine_seconds() -> dict[str, float]:
    """The whole machine's idle and iowait seconds so far, summed over its cores (/proc/stat; Linux)."""
    with open("/proc/stat") as f:
        ticks = [int(x) for x in f.readline().split()[1:6]]
    return {"idle": ticks[3] / os.sysconf("SC_CLK_TCK"), "iowait": ticks[4] / os.sysconf("SC_CLK_TCK")}


def timed(fn, client=None) -> tuple[float, float]:
    """(wall, CPU) seconds of ``fn()``; CPU of this process, or summed over the client's workers."""
    measure = (lambda: sum(client.run(cpu_seconds).values())) if client is not None else cpu_seconds
    c0, t0 = measure(), time.perf_counter()
    fn()
    t1 = time.perf_counter()
    return t1 - t0, measure() - c0


def in_process(spec) -> tuple[float, list]:
    renderer = make_renderer(spec)
    t0 = time.perf_counter()
    frames = []
    for i in range(spec.dataset.scenes):
        scene = generate_scene(spec, i)
        outs = renderer.render(scene, 0, set(spec.outputs.modalities()))
        if i == 0:
            frames = [(scene, f, o) for f, o in enumerate(outs)]
    return time.perf_counter() - t0, frames


def in_process_files(spec, out: Path) -> float:
    t0 = time.perf_counter()
    writer.prepare(out, writer.dataset_metadata(spec))
    for s in range(writer.shard_count(spec)):
        writer.write_shard(spec, s, out)
    return time.perf_counter() - t0


def pool(spec, out: Path, client, shards: list | None = None) -> float:
    """Seconds of ``render_dataset``; ``shards`` gets (worker, start, stop) of each shard task's compute (Dask's
    task stream; a task's compute includes its end, the wait for its last files, which overlaps the next shard)."""
    t0 = time.perf_counter()
    with get_task_stream(client) as stream:
        report = render_dataset(spec, out, progress=False, client=client)
    elapsed = time.perf_counter() - t0
    assert not report.failed, report.failed
    if shards is not None:
        shards.extend(
            (t["worker"], s["start"], s["stop"])
            for t in stream.data
            for s in t["startstops"]
            if s["action"] == "compute"
        )
    return elapsed


def thread_spans(tasks: list[tuple[str, float, float]]) -> list[tuple[str, float, float]]:
    """Each shard task's time on its worker's thread: from its start to its end or, if sooner, the start of the
    worker's next task (a shard hands its thread on once rendered, and its last files are written beside the next
    one: ``worldgen.jobs.shard_task``), so that a worker's spans do not overlap."""
    spans = []
    for worker in {w for w, _, _ in tasks}:
        mine = sorted(t for t in tasks if t[0] == worker)
        for (_, a, b), nxt in zip(mine, mine[1:] + [(worker, float("inf"), 0.0)]):
            spans.append((worker, a, min(b, nxt[1])))
    return spans


def busy_seconds(tasks: list[tuple[str, float, float]]) -> float:
    """Seconds in which each worker's thread ran a shard task, summed over workers."""
    return sum(durations(tasks))


def durations(tasks: list[tuple[str, float, float]]) -> list[float]:
    """Each task's seconds on its worker's thread (:func:`thread_spans`)."""
    return [b - a for _, a, b in thread_spans(tasks)]


def best_split(seconds: list[float]) -> float:
    """The makespan of the most even split of the tasks over two workers (subset sums, to the millisecond)."""
    ms = [round(t * 1e3) for t in seconds]
    sums = 1  # bit k set: some subset of the tasks takes k ms
    for t in ms:
        sums |= sums << t
    half = sum(ms) // 2
    low = max(k for k in range(half + 1) if sums >> k & 1)
    return (sum(ms) - low) / 1e3


def breakdown(spec, frames, folder: Path) -> dict[str, float]:
    """Seconds per frame of each writing step, for scene 0's frames, as the writer takes them: what the rendering
    thread does (encoding), what the sealing thread does beside it (write and blake3: its wall time and its CPU
    time, what it takes from a core another worker could use), and the fsyncs a shard's end waits for."""
    codec, half = spec.outputs.compression, spec.outputs.half_float
    keys = ("encode EXR + NPZ (rendering thread)", "seal: write + blake3, wall", "seal CPU", "fsync at the shard's end")
    t = dict.fromkeys(keys, 0.0)
    for scene, f, arrays in frames:
        sample = Sample(scene.index, scene.cameras[0].name, f, arrays, writer.frame_metadata(scene, 0, f))
        t0 = time.perf_counter()
        files, give_back = writer.encode_reusing(folder, sample, codec, half)  # as the writer encodes
        t1, c1 = time.perf_counter(), time.thread_time()
        writer.seal_files(folder, files, sync=False)
        give_back()
        t2, c2 = time.perf_counter(), time.thread_time()
        writer.sync_files(folder, [name for name, _ in files])
        t3 = time.perf_counter()
        for key, dt in zip(keys, (t1 - t0, t2 - t1, c2 - c1, t3 - t2)):
            t[key] += dt
    return {k: v / len(frames) for k, v in t.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "scenespecs" / "pile.toml"))
    ap.add_argument("--scenes", type=int, default=16)
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--compression", default=None, help="[outputs] compression (default: the spec's)")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    w, h = map(int, args.resolution.split("x"))
    overrides = [f"dataset.scenes={args.scenes}", f"camera.resolution=[{w},{h}]"]
    if args.compression:
        overrides.append(f'outputs.compression="{args.compression}"')
    spec = load_spec(args.spec, overrides)
    n = spec.dataset.scenes * spec.dataset.frames
    print(
        f"spec {Path(args.spec).name}: {spec.dataset.scenes} scenes x {spec.dataset.frames} frames at {w}x{h}, "
        f"compression {spec.outputs.compression}{' + half' if spec.outputs.half_float else ''}, "
        f"modalities {', '.join(spec.outputs.modalities())}; medians of {args.repeats} alternating repeats "
        f"(shared machine: ratios are the figure); load average {load_average()}"
    )
    runs: dict[str, list[float]] = {"bare": [], "files": [], "pool1": [], "pool2": []}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    waits: dict[str, list[dict]] = {k: [] for k in runs}  # the machine's idle / iowait share of two cores
    tasks: dict[str, list[list]] = {"pool1": [], "pool2": []}  # per repeat: (worker, start, stop) of each shard task
    with (
        tempfile.TemporaryDirectory(prefix="worldgen-bench-") as tmp,
        local_cluster(1) as lc1,
        Client(lc1) as c1,
        local_cluster(2) as lc2,
        Client(lc2) as c2,
    ):
        tmp = Path(tmp)
        warm = load_spec(args.spec, overrides + ["dataset.scenes=2", "dataset.frames=1"])
        for c in (c1, c2):  # imports, asset loading and caches are start-up, not rendering
            pool(warm, tmp / "warm", c)
            shutil.rmtree(tmp / "warm")
        for r in range(args.repeats):
            frames = []
            wall, used = timed(lambda frames=frames: frames.extend(in_process(spec)[1]))
            runs["bare"].append(wall)
            cpu["bare"].append(used)
            tasks["pool1"].append([])
            tasks["pool2"].append([])
            for key, fn, client in (
                ("files", lambda o: in_process_files(spec, o), None),
                ("pool1", lambda o: pool(spec, o, c1, tasks["pool1"][-1]), c1),
                ("pool2", lambda o: pool(spec, o, c2, tasks["pool2"][-1]), c2),
            ):
                out = tmp / f"{key}-{r}"
                m0 = machine_seconds()
                wall, used = timed(lambda fn=fn, out=out: fn(out), client)
                m1 = machine_seconds()
                runs[key].append(wall)
                cpu[key].append(used)
                waits[key].append({k: (m1[k] - m0[k]) / (2 * wall) for k in m0})
                shutil.rmtree(out)
        parts = breakdown(spec, frames, tmp)
    med = {k: statistics.median(v) for k, v in runs.items()}
    mcpu = {k: statistics.median(v) for k, v in cpu.items()}
    print(f"in-process          : {n / med['bare']:6.2f} frames/s (baseline)")
    print(f"in-process + files  : x{med['files'] / med['bare']:.3f} of in-process (cost of writing)")
    print(
        f"pool, 1 worker      : x{med['pool1'] / med['bare']:.3f} of in-process "
        f"(x{med['pool1'] / med['files']:.3f} of in-process + files: cost of Dask)"
    )
    print(f"pool, 2 workers     : speed-up over 1 worker x{med['pool1'] / med['pool2']:.2f}")
    work = [busy_seconds(ts) for ts in tasks["pool2"]]
    slow = statistics.median(b / busy_seconds(ts1) for b, ts1 in zip(work, tasks["pool1"]))
    idle = statistics.median(1 - busy_seconds(ts) / (2 * wall) for ts, wall in zip(tasks["pool2"], runs["pool2"]))
    bound = statistics.median(b / best_split(durations(ts)) for b, ts in zip(work, tasks["pool2"]))
    print(
        f"  taken apart       : shards x{slow:.3f} slower when two run at once, a worker idle {idle:.1%} of the run; "
        f"the best split of these {len(tasks['pool2'][0])} shards in two allows x{bound:.2f} "
        f"(x{2 / slow:.2f} at this slow-down without idling)"
    )
    print(
        f"CPU time (user+sys) : in-process + files x{mcpu['files'] / mcpu['bare']:.3f}, pool 1 worker "
        f"x{mcpu['pool1'] / mcpu['bare']:.3f}, pool 2 workers x{mcpu['pool2'] / mcpu['bare']:.3f} of in-process "
        f"(robust to other jobs on the machine: their load changes wall time, not this work's CPU time)"
    )
    share = {k: statistics.median(w[k] for w in waits["pool2"]) for k in ("idle", "iowait")}
    print(
        f"machine, pool 2     : its two cores idle {share['idle']:.1%} and waiting on I/O {share['iowait']:.1%} "
        f"of the run (/proc/stat: what no process could use)"
    )
    print(f"load average after  : {load_average()}")
    frame = med["bare"] / n
    print(
        "writing, per frame  : "
        + ", ".join(f"{k} {v * 1e3:.1f} ms ({v / frame:.1%})" for k, v in parts.items())
        + f" of a {frame * 1e3:.0f} ms frame"
    )


if __name__ == "__main__":
    main()
