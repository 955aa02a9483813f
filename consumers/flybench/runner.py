"""The benchmark: every episode of a task spec, flown, written, resumed, summarised.

Episode ``i`` flies scene ``i`` of the spec; the simulated vehicle's generator is
``scene_rng(seed, i, STREAM_FLY)``, so an episode is a function of (spec, i, perception, policy)
and a rerun of a killed benchmark flies only the episodes with no shard, with the same bytes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from worldgen.format import SHARDS_DIR, atomic_write_bytes, shard_name
from worldgen.pipeline import generate_scene
from worldgen.randomness import scene_rng
from worldgen.renderers import make_renderer
from worldgen.spec import Spec

from .agents import check_pair
from .episode import LATENCY, TIMEOUT, fly
from .plot import draw_paths
from .store import open_benchmark, read_episode, read_latency, run_config, write_episode
from .world import KINDS, TaskWorld

STREAM_FLY = 30  # the simulated vehicle's draws (gusts); the scene keeps its own streams
SUMMARY_FILE, PATHS_FILE = "summary.json", "paths.png"
GENERATORS = (*(k for k in KINDS if k != "street"), "city")  # the city's scenes are the street task


def vehicle_seed(spec: Spec, index: int) -> int:
    return int(scene_rng(spec.dataset.seed, index, STREAM_FLY).integers(2**32))


def task_world(spec: Spec, index: int) -> TaskWorld:
    """Scene ``index`` of ``spec`` as a task world, the perception seeing it through the spec's renderer."""
    return TaskWorld(generate_scene(spec, index), None if spec.render.renderer == "raycast" else make_renderer(spec))


def fly_episode(
    spec: Spec,
    index: int,
    perception: str,
    policy: str,
    timeout: float = TIMEOUT,
    keep_depth: bool = False,
    latency: float = LATENCY,
    checkpoint=None,
    tof: str = "realistic",
):
    """(world, episode) of episode ``index``: in memory, nothing written."""
    world = task_world(spec, index)
    return world, fly(
        world, perception, policy, vehicle_seed(spec, index), timeout, keep_depth, latency, checkpoint, tof
    )


def run_benchmark(
    spec: Spec,
    out: str | Path,
    perception: str,
    policy: str,
    timeout: float = TIMEOUT,
    progress: bool = True,
    latency: float = LATENCY,
    checkpoint=None,
    tof: str = "realistic",
) -> dict:
    """Fly every unfinished episode into ``out``, then write and return the summary."""
    out = Path(out)
    if spec.generator.kind not in GENERATORS:
        raise ValueError(
            f"generator.kind: flybench flies {', '.join(GENERATORS)} scenes (city: the car's street "
            f"task), got {spec.generator.kind!r}"
        )
    check_pair(perception, policy)
    config = run_config(spec, perception, policy, timeout, latency, checkpoint, tof)
    episodes = spec.dataset.scenes
    todo = open_benchmark(out, spec, config, episodes)
    bar = tqdm(
        total=episodes,
        initial=episodes - len(todo),
        unit="episode",
        disable=not progress,
        desc=f"{spec.dataset.name} {perception}/{policy}",
    )
    for i in todo:
        world, ep = fly_episode(
            spec, i, perception, policy, timeout, keep_depth=True, latency=latency, checkpoint=checkpoint, tof=tof
        )
        write_episode(out, world, ep, config)
        bar.set_postfix_str(ep.outcome)
        bar.update()
    bar.close()
    return write_summary(out, spec, episodes)


def summarise(rows: list[dict], reference: list[dict] | None = None) -> dict:
    """Success rate, time, path length, minimum clearance and perception latency over episodes; with
    ``reference`` (the same scenes flown with ground-truth depth), the mean path length increase on the
    scenes both succeeded in."""
    ok = [r for r in rows if r["success"]]
    s = {
        "episodes": len(rows),
        "success_rate": len(ok) / len(rows) if rows else float("nan"),
        "collisions": sum(r["outcome"] == "collision" for r in rows),
        "timeouts": sum(r["outcome"] == "timeout" for r in rows),
        "mean_time_success": float(np.mean([r["time"] for r in ok])) if ok else None,
        "mean_path_length_success": float(np.mean([r["path_length"] for r in ok])) if ok else None,
        "mean_safe_point_error": _mean([r.get("safe_point_error") for r in rows]),
        "mean_min_clearance": float(np.mean([r["min_clearance"] for r in rows])) if rows else None,
        **{f"{k}_latency_ms": _median_ms([r.get(f"{k}_latency") for r in rows]) for k in ("perception", "render")},
    }
    if reference is not None:
        ref = {r["scene"]: r for r in reference if r["success"]}
        pairs = [(r["path_length"], ref[r["scene"]]["path_length"]) for r in ok if r["scene"] in ref]
        s["path_length_increase"] = float(np.mean([a / b - 1 for a, b in pairs])) if pairs else None
    return s


def _mean(values) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def _median_ms(values) -> float | None:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v) * 1e3) if v else None


def load_rows(out: Path, episodes: int) -> list[dict]:
    """Each finished episode's metrics with the latencies measured when it was flown."""
    rows = []
    for i in range(episodes):
        if (out / SHARDS_DIR / shard_name(i) / "episode.json").exists():
            lat = read_latency(out, i)
            rows.append(
                {**read_episode(out, i)[0], "render_latency": lat["render"], "perception_latency": lat["perception"]}
            )
    return rows


def write_summary(out: Path, spec: Spec, episodes: int) -> dict:
    rows = load_rows(out, episodes)
    summary = {
        "task": rows[0]["task"] if rows else None,
        "perception": rows[0]["perception"] if rows else None,
        "policy": rows[0]["policy"] if rows else None,
        **summarise(rows),
        "per_episode": rows,
    }
    atomic_write_bytes(out / SUMMARY_FILE, (json.dumps(summary, indent=1, sort_keys=True) + "\n").encode())
    trajectories = [read_episode(out, r["scene"])[1]["trajectory"] for r in rows]
    worlds = [TaskWorld(generate_scene(spec, r["scene"])) for r in rows]
    atomic_write_bytes(out / PATHS_FILE, draw_paths(worlds, trajectories, [r["outcome"] for r in rows]))
    return summary


def table(summaries: list[dict]) -> str:
    """The printed table, one row per (task, perception, policy)."""
    head = (
        f"{'task':8} {'perception':10} {'policy':8} {'n':>4} {'success':>8} {'collide':>7} {'time s':>7} "
        f"{'path m':>7} {'+path':>7} {'sp err':>7} {'min clr':>8} {'perc ms':>7} {'rend ms':>7}"
    )
    lines = [head, "-" * len(head)]
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    for s in summaries:
        lines.append(
            f"{s['task'] or '-':8} {s['perception'] or '-':10} {s['policy'] or '-':8} {s['episodes']:>4} "
            f"{fmt(100 * s['success_rate'], '7.1f')}% {s['collisions']:>7} "
            f"{fmt(s['mean_time_success'], '7.2f')} {fmt(s['mean_path_length_success'], '7.2f')} "
            f"{fmt(s.get('path_length_increase') and 100 * s['path_length_increase'], '6.1f')}% "
            f"{fmt(s['mean_safe_point_error'], '7.1f')} {fmt(s['mean_min_clearance'], '8.3f')} "
            f"{fmt(s['perception_latency_ms'], '7.2f')} "
            f"{fmt(s['render_latency_ms'], '7.2f')}"
        )
    return "\n".join(lines)
