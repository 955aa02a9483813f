"""The Dask pool: embedded cluster, an external scheduler, batch scripts, retries, kill and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import render_in_process, tree_bytes

from worldgen import pipeline, writer
from worldgen.format import SHARDS_DIR
from worldgen.jobs import render_dataset
from worldgen.spec import load_spec

PY = sys.executable


def worldgen_cmd(*args):
    return [PY, "-m", "worldgen.cli.main", *map(str, args)]


def reference(spec, out):
    return tree_bytes(render_in_process(spec, out))


def test_local_cluster_matches_in_process(tiny_spec_path, tmp_path):
    spec = load_spec(tiny_spec_path)
    report = render_dataset(spec, tmp_path / "pool", workers=2, progress=False)
    assert report.rendered == [0, 1, 2] and not report.failed
    assert tree_bytes(tmp_path / "pool") == reference(spec, tmp_path / "ref")
    again = render_dataset(spec, tmp_path / "pool", workers=2, progress=False)
    assert again.skipped == [0, 1, 2] and again.rendered == []


@pytest.mark.parametrize("error,tries", [(ValueError, 1), (OSError, 3)], ids=["deterministic", "transient"])
def test_failed_scene_is_reported_after_the_retries_that_can_help(tiny_spec_path, tmp_path, monkeypatch, error, tries):
    """A shard is a pure function of (spec, shard): its own exception fails once; an OSError is retried."""
    from distributed import Client, LocalCluster

    spec = load_spec(tiny_spec_path)
    attempts = []
    real = pipeline.generate_scene

    def flaky(spec, index):
        if index == 1:
            attempts.append(index)
            raise error("scene 1 is cursed")
        return real(spec, index)

    monkeypatch.setattr(pipeline, "generate_scene", flaky)
    with (
        LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=":0") as lc,
        Client(lc) as client,
    ):
        report = render_dataset(spec, tmp_path, retries=2, progress=False, client=client)
    assert report.rendered == [0, 2]
    assert [f.shard for f in report.failed] == [1] and report.failed[0].scenes == [1]
    assert f"{error.__name__}: scene 1 is cursed" in report.failed[0].error
    assert "in flaky" in report.failed[0].traceback
    assert len(attempts) == tries
    assert writer.pending_shards(tmp_path, spec) == [1]
    assert not list((tmp_path / SHARDS_DIR).glob(".tmp-*"))


def test_cli_exit_status_on_failure(tmp_path):
    """A shard that fails at render time (an asset list edited after validation) exits 1 and names its scenes."""
    (tmp_path / "a.txt").write_text("# empty\n")
    (tmp_path / "s.toml").write_text((Path(__file__).parent.parent / "scenespecs" / "pile.toml").read_text())
    r = subprocess.run(
        worldgen_cmd(
            "render",
            tmp_path / "s.toml",
            "--out",
            tmp_path / "o",
            "--quiet",
            "--retries",
            "0",
            "--set",
            "generator.pile.assets=['list:a.txt']",
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1
    assert "a.txt" in r.stderr


@pytest.mark.slow
def test_kill_and_resume_is_identical(tiny_spec_path, tmp_path):
    spec_args = ["--set", "dataset.scenes=6", "--set", "camera.resolution=[96,72]"]
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        worldgen_cmd("render", tiny_spec_path, "--out", out, "--workers", "1", "--quiet", *spec_args),
        start_new_session=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / SHARDS_DIR).glob("0*"))) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list((out / SHARDS_DIR).glob("0*")))
    assert 2 <= done < 6, f"kill came too late ({done} shards)"
    r = subprocess.run(
        worldgen_cmd("render", tiny_spec_path, "--out", out, "--workers", "2", *spec_args),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert f"{6 - done} shards rendered, {done} already finished" in r.stdout
    spec = load_spec(tiny_spec_path, [a for a in spec_args if a != "--set"])
    assert tree_bytes(out) == reference(spec, tmp_path / "ref")


@pytest.mark.slow
def test_external_scheduler_and_two_workers(tiny_spec_path, tmp_path):
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    procs = [
        subprocess.Popen(
            [
                PY,
                "-m",
                "distributed.cli.dask_scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=env,
        )
    ]
    try:
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for name in ("w1", "w2"):
            procs.append(
                subprocess.Popen(
                    [
                        PY,
                        "-m",
                        "distributed.cli.dask_worker",
                        address,
                        "--nthreads",
                        "1",
                        "--name",
                        name,
                        "--no-dashboard",
                        "--host",
                        "127.0.0.1",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                    env=env,
                )
            )
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
            r = subprocess.run(
                worldgen_cmd("render", tiny_spec_path, "--out", tmp_path / "ext", "--scheduler", address, "--quiet"),
                capture_output=True,
                text=True,
                timeout=300,
            )
            assert r.returncode == 0, r.stderr
            executed = c.run(lambda dask_worker: dask_worker.state.executed_count)
            assert len(executed) == 2 and all(n >= 1 for n in executed.values()), executed
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    spec = load_spec(tiny_spec_path)
    assert tree_bytes(tmp_path / "ext") == reference(spec, tmp_path / "ref")


def test_print_job_script_slurm(tiny_spec_path):
    env = dict(
        os.environ,
        DASK_JOBQUEUE__SLURM__CORES="4",
        DASK_JOBQUEUE__SLURM__MEMORY="16GB",
        DASK_JOBQUEUE__SLURM__QUEUE="gpu",
        DASK_JOBQUEUE__SLURM__WALLTIME="02:00:00",
    )
    r = subprocess.run(
        worldgen_cmd("render", tiny_spec_path, "--out", "unused", "--cluster", "slurm", "--print-job-script"),
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "#SBATCH -p gpu" in r.stdout and "#SBATCH -t 02:00:00" in r.stdout
    assert "#SBATCH --cpus-per-task=4" in r.stdout and "#SBATCH --mem=15G" in r.stdout
    assert f"{PY} -m distributed.cli.dask_worker" in r.stdout and "--nthreads 1" in r.stdout
    assert not Path("unused").exists()


def test_job_script_needs_configuration(tiny_spec_path, tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_JOBQUEUE")}
    env["DASK_CONFIG"] = str(tmp_path)  # no jobqueue.yaml here
    r = subprocess.run(
        worldgen_cmd("render", tiny_spec_path, "--out", tmp_path / "o", "--cluster", "pbs", "--print-job-script"),
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [r.stderr.strip()]
    assert "set jobqueue.pbs.cores and jobqueue.pbs.memory" in r.stderr


def test_embedded_pool_workers_keep_glibc_dynamic_mmap_threshold(monkeypatch):
    """Dask's default MALLOC_TRIM_THRESHOLD_ made a worker fault in every large array (+40 % CPU): not set."""
    import os

    from distributed import Client

    from worldgen.jobs import local_cluster

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    with local_cluster(1) as lc, Client(lc) as client:
        env = client.run(
            lambda: (
                os.environ.get("MALLOC_TRIM_THRESHOLD_"),
                os.environ.get("OMP_NUM_THREADS"),
                __import__("dask").config.get("distributed.worker.profile.enabled"),
            )
        )
    assert list(env.values()) == [(None, "1", False)]  # Dask's thread limits stay; no profiler
    assert "MALLOC_TRIM_THRESHOLD_" not in os.environ  # nothing leaked into this process either


_QUEUED_BEHIND = []  # per shard: how many other tasks waited in its worker's own queue while it ran


def _write_shard_noting_worker_queue(spec, shard, out, rendered):
    """write_shard, noting the worker's local queue (module level: in-process workers share this list)."""
    from distributed import get_worker

    time.sleep(0.3)  # long enough for any other task the scheduler sends this worker to arrive
    _QUEUED_BEHIND.append(len(get_worker().state.ready))
    return writer.write_shard(spec, shard, out, rendered)


def test_pool_hands_a_shard_only_to_a_free_worker(tiny_spec_path, tmp_path, monkeypatch):
    """No shard ever waits in a busy worker's queue: one is submitted per worker thread as others finish.

    Dask alone sends two to each single-threaded worker (placement up front, or worker-saturation 1.1), and the
    second can wait behind a long one while another worker idles (bench/bench_pipeline.py).
    """
    from distributed import Client, LocalCluster

    from worldgen import jobs

    monkeypatch.setattr(jobs, "write_shard", _write_shard_noting_worker_queue)
    _QUEUED_BEHIND.clear()
    spec = load_spec(tiny_spec_path, ["dataset.scenes=6"])
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=":0") as lc,
        Client(lc) as client,
    ):
        report = render_dataset(spec, tmp_path, progress=False, client=client)
    assert report.rendered == list(range(6)) and not report.failed
    assert _QUEUED_BEHIND == [0] * 6


_STARTED: list[tuple[int, str]] = []  # (shard, worker address) as shards start
_RELEASE_SHARD_0 = __import__("threading").Event()


def _write_shard_holding_shard_0(spec, shard, out, rendered):
    """write_shard, noting where each shard starts; shard 0 waits for the test (module level: in-process workers)."""
    from distributed import get_worker

    _STARTED.append((shard, get_worker().address))
    if shard == 0:
        assert _RELEASE_SHARD_0.wait(60)
    return writer.write_shard(spec, shard, out, rendered)


def test_pool_gives_shards_to_a_worker_that_joins_while_it_runs(tiny_spec_path, tmp_path, monkeypatch):
    """A cluster that grows (a dask-jobqueue job that starts late) gets shards on its new worker while the first
    worker is still busy, not only when a shard finishes."""
    import threading

    from distributed import Client, LocalCluster

    from worldgen import jobs

    monkeypatch.setattr(jobs, "write_shard", _write_shard_holding_shard_0)
    _STARTED.clear()
    _RELEASE_SHARD_0.clear()
    spec = load_spec(tiny_spec_path)
    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc,
        Client(lc) as client,
    ):
        reports = []
        run = threading.Thread(
            target=lambda: reports.append(render_dataset(spec, tmp_path, progress=False, client=client))
        )
        run.start()
        try:
            deadline = time.monotonic() + 60
            while not _STARTED and time.monotonic() < deadline:
                time.sleep(0.05)
            lc.scale(2)
            while len(_STARTED) < 3 and time.monotonic() < deadline:  # shards 1 and 2, on the new worker
                time.sleep(0.05)
            during = list(_STARTED)
        finally:
            _RELEASE_SHARD_0.set()
            run.join(120)
    first = during[0][1]
    assert [s for s, _ in during] == [0, 1, 2] and all(w != first for _, w in during[1:])
    assert reports[0].rendered == [0, 1, 2] and not reports[0].failed


_TIMES: list[tuple[str, int, float]] = []  # ("start" | "rendered" | "end", shard, time) as shards run


def _write_shard_timed(spec, shard, out, rendered):
    """write_shard, noting when the shard starts, is rendered and ends (module level: in-process workers)."""

    def note_rendered():
        _TIMES.append(("rendered", shard, time.monotonic()))
        rendered()

    _TIMES.append(("start", shard, time.monotonic()))
    try:
        return writer.write_shard(spec, shard, out, note_rendered)
    finally:
        _TIMES.append(("end", shard, time.monotonic()))


@pytest.mark.parametrize("fail_once", [False, True], ids=["ok", "shard-1-end-fails-once"])
def test_next_shard_renders_while_the_last_files_are_written(tiny_spec_path, tmp_path, monkeypatch, fail_once):
    """A worker's thread goes to the next shard once a shard's frames are rendered: with a slow shard end (the
    fsyncs, here 0.5 s) shard k + 1 starts before shard k ends, yet no two shards ever render at once on the one
    thread; an OSError in a shard's end, after its thread was handed on, is retried like any other, and the
    dataset is the in-process one byte for byte."""
    from distributed import Client, LocalCluster

    from worldgen import jobs

    real_sync = writer.sync_files
    failed = []

    def slow_sync(folder, names):
        time.sleep(0.5)
        if fail_once and not failed and ".tmp-000001-" in folder.name:
            failed.append(folder)
            raise OSError("the disk hiccuped")
        real_sync(folder, names)

    monkeypatch.setattr(jobs, "write_shard", _write_shard_timed)
    monkeypatch.setattr(writer, "sync_files", slow_sync)
    _TIMES.clear()
    spec = load_spec(tiny_spec_path)
    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc,
        Client(lc) as client,
    ):
        report = render_dataset(spec, tmp_path / "pool", progress=False, client=client)
    assert report.rendered == [0, 1, 2] and not report.failed
    assert len(failed) == int(fail_once)
    runs = []  # (shard, start, rendered, end) of each try, in start order
    for what, shard, t in _TIMES:
        if what == "start":
            runs.append([shard, t, None, None])
        else:
            run = next(r for r in reversed(runs) if r[0] == shard)
            run[2 if what == "rendered" else 3] = t
    assert [r[0] for r in runs] == ([0, 1, 2, 1] if fail_once else [0, 1, 2])
    for before, after in zip(runs, runs[1:]):
        assert before[2] <= after[1]  # one shard renders at a time
    for before, after in zip(runs[:2], runs[1:3]):
        assert after[1] < before[3]  # the next starts before the shard ends (a retry starts once the failure is in)
    assert tree_bytes(tmp_path / "pool") == reference(spec, tmp_path / "ref")


def test_cycles_shards_render_on_any_worker_thread(tmp_path):
    """bpy driven from a second thread of a process segfaults or hangs Blender, yet a Dask worker runs each task on
    one of its threads, and a shard that has handed its thread on is followed by one on a new thread: on a worker
    with two threads, three Cycles shards render (their bpy work one after the other on the worker's one Blender
    thread) and give the in-process dataset byte for byte (the pool in a subprocess, so that a hang fails the test).
    With each task driving bpy on its own thread, the worker crashed and the shards failed (KilledWorker)."""
    sets = ["render.cycles.samples=1", "dataset.scenes=3", "dataset.frames=2", "camera.resolution=[32,24]"]
    path = str(Path(__file__).resolve().parents[1] / "scenespecs" / "pile_cycles.toml")
    script = f"""
from distributed import Client, LocalCluster
from worldgen.jobs import render_dataset
from worldgen.spec import load_spec

if __name__ == "__main__":
    spec = load_spec({path!r}, {sets!r})
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as lc:
        with Client(lc) as client:
            report = render_dataset(spec, {str(tmp_path / "pool")!r}, client=client, progress=False)
    print(report.rendered, [f.error for f in report.failed])
"""
    run = subprocess.run([PY, "-c", script], capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.splitlines()[-1] == "[0, 1, 2] []", run.stdout[-2000:]
    assert tree_bytes(tmp_path / "pool") == reference(load_spec(path, sets), tmp_path / "ref")


def test_embedded_pool_keeps_its_housekeeping_slow():
    """The embedded pool's workers run with QUIET_POOL's intervals (an idle 2-worker pool took 7.7 % of a core
    with Dask's defaults), and its scheduler ticks as slowly; Dask's own configuration is left as it was."""
    import dask
    from distributed import Client

    from worldgen.jobs import QUIET_POOL, local_cluster

    before = {k: dask.config.get(k) for k in QUIET_POOL}
    with local_cluster(1) as lc, Client(lc) as client:
        seen = client.run(lambda: {k: __import__("dask").config.get(k) for k in QUIET_POOL})
        scheduler_tick = lc.scheduler.periodic_callbacks["tick"].callback_time
    assert list(seen.values()) == [QUIET_POOL]
    assert scheduler_tick == 1000  # ms
    assert {k: dask.config.get(k) for k in QUIET_POOL} == before
