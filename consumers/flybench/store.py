"""Episodes in the shard format: one shard per episode, readable by ``worldgen.data`` and ``worldgen inspect``.

A benchmark folder is a WorldGen dataset (docs/FORMAT.md "Closed-loop episodes"): ``dataset.json``
describes one camera, ``flybench``, with the ``depth`` modality, and one shard per episode
(``shard-NNNNN`` = episode NNNNN = scene NNNNN of the task spec). A shard's samples are the
perception steps: frame k is the view at simulated time ``k / 8 Hz`` with the depth the vehicle
rendered and, in its NPZ, the usual per-frame metadata (the flown camera pose, the scene's objects
at that time, the task keys) plus ``sticks`` (the policy's decision) and ``vehicle`` (the state row
at that time). Each shard also holds ``episode.npz`` (the whole ``trajectory`` at every control tick,
``decisions``) and ``episode.json`` (outcome and metrics); the manifest checksums all of them.
Wall-clock latencies are measurements of the machine, not data: they go to ``latency/NNNNNN.json``
beside the shards, so a shard is byte-identical however often it is flown.

Shards are published by :func:`worldgen.writer.publish_shard` (atomic), so an episode exists
completely or not at all, and a rerun resumes at the first episode with no shard.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from worldgen.format import (
    MODALITIES,
    SHARDS_DIR,
    atomic_write_bytes,
    file_matches_entry,
    load_dataset_json,
    load_manifest,
    npz_bytes,
    read_npz,
    sample_stem,
    sha256_file,
    shard_name,
    write_frame,
)
from worldgen.scene import Scene
from worldgen.spec import Spec, canonical_json
from worldgen.writer import dataset_metadata, frame_metadata, index_shard, prepare, publish_shard, sample_entry

from .episode import PERCEPTION_EVERY, RATE_HZ, TRAJECTORY_COLUMNS, Episode
from .world import TaskWorld

CAMERA = "flybench"
LATENCY_DIR = "latency"
PERCEPTION_HZ = RATE_HZ / PERCEPTION_EVERY


def run_config(
    spec: Spec,
    perception: str,
    policy: str,
    timeout: float,
    latency: float,
    checkpoint: str | Path | None = None,
    tof: str = "realistic",
) -> dict:
    """What an episode is a function of, besides its index: a benchmark folder holds one configuration
    (a learned perception's weights by their sha256; TinyDepth's ToF model)."""
    weights = None
    if perception == "tinydepth":
        from .agents import default_tinydepth_checkpoint

        path = Path(checkpoint) if checkpoint else default_tinydepth_checkpoint()
        if not path.is_file():
            raise FileNotFoundError(f"--checkpoint: {path}: no TinyDepth checkpoint")
        weights = sha256_file(path)
    elif perception == "ajna":
        from .agents import default_ajna_checkpoint

        weights = sha256_file(default_ajna_checkpoint(checkpoint))
    return {
        "spec_sha256": spec.sha256(),
        "perception": perception,
        "policy": policy,
        "timeout": timeout,
        "latency": latency,
        "takeoff": "LOITER",
        "weights_sha256": weights,
        "tof": tof if perception == "tinydepth" else None,
        "override_hz": RATE_HZ,
        "perception_hz": PERCEPTION_HZ,
        "trajectory_columns": list(TRAJECTORY_COLUMNS),
    }


def benchmark_metadata(spec: Spec, config: dict, episodes: int) -> dict:
    """dataset.json of a benchmark folder: the task spec's, with the flown camera and one shard per episode."""
    meta = dataset_metadata(spec)
    del meta["shard_plan"]  # listed instead (format.plan_of): an episode's sample count is known when flown
    w, h = spec.camera.resolution
    meta.update(
        {
            "name": f"{spec.dataset.name}-flybench-{config['perception']}-{config['policy']}",
            "spec_sha256": hashlib.sha256(canonical_json(config).encode()).hexdigest(),
            "fps": PERCEPTION_HZ,
            "frames_per_scene": int(config["timeout"] * PERCEPTION_HZ) + 1,  # at most: an episode ends early
            "cameras": [
                {
                    "name": CAMERA,
                    "width": w,
                    "height": h,
                    "camera_to_rig": np.eye(4).tolist(),
                    "modalities": [MODALITIES["depth"].describe(w, h)],
                }
            ],
            "modalities": [MODALITIES["depth"].describe(w, h)],
            "shards": [{"id": shard_name(i), "scenes": [i], "samples": None} for i in range(episodes)],
            "flybench": config,
        }
    )
    return meta


def open_benchmark(out: Path, spec: Spec, config: dict, episodes: int) -> list[int]:
    """Create or reopen ``out`` (refusing another configuration's folder); the episodes still to fly."""
    prepare(out, benchmark_metadata(spec, config, episodes))
    return [i for i in range(episodes) if load_manifest(out / SHARDS_DIR / shard_name(i)) is None]


def _episode_scene(world: TaskWorld, ep: Episode) -> Scene:
    """The scene as flown: one frame per perception step, the vehicle's camera, objects at those times."""
    s, cam = world.scene, world.scene.cameras[0]
    frames = [world.frame_at(t) for t in ep.captured]
    objects = [
        dataclasses.replace(o, poses=o.poses[frames], visible=None if o.visible is None else o.visible[frames])
        for o in s.objects
    ]
    camera = dataclasses.replace(cam, name=CAMERA, poses=ep.poses, K_frames=None, K=cam.intrinsics(0))
    return dataclasses.replace(s, frames=len(frames), fps=PERCEPTION_HZ, objects=objects, cameras=[camera])


def write_episode(out: Path, world: TaskWorld, ep: Episode, config: dict) -> dict:
    """Publish episode ``ep`` as its shard; returns the manifest."""
    if len(ep.depth) != len(ep.decisions):
        raise ValueError("flybench: the episode was flown without keep_depth; nothing to write")
    scene = _episode_scene(world, ep)
    ticks = np.searchsorted(ep.trajectory[:, 0], ep.decisions[:, 0])

    def fill(tmp: Path, seal) -> list[dict]:
        samples = []
        for k, depth in enumerate(ep.depth):
            meta = {
                **frame_metadata(scene, 0, k),
                "sticks": ep.decisions[k, 1:],
                "vehicle": ep.trajectory[ticks[k]],
                "policy_safe_point": ep.safe_points[k, :2],
                "safe_point": ep.safe_points[k, 2:],
            }
            names = write_frame(tmp, sample_stem(ep.scene, CAMERA, k), {"depth": depth}, meta)
            samples.append(sample_entry(meta, names))
            seal(names)
        (tmp / "episode.npz").write_bytes(
            npz_bytes(
                {
                    "trajectory": ep.trajectory,
                    "decisions": ep.decisions,
                    "safe_points": ep.safe_points,
                    "captured": ep.captured,
                    "trajectory_columns": np.array(TRAJECTORY_COLUMNS),
                }
            )
        )
        (tmp / "episode.json").write_text(json.dumps(ep.metrics, indent=1, sort_keys=True) + "\n")
        return samples

    manifest = publish_shard(out, shard_name(ep.scene), [ep.scene], load_dataset_json(out)["spec_sha256"], fill)
    index_shard(out, ep.scene, manifest)
    (out / LATENCY_DIR).mkdir(exist_ok=True)
    atomic_write_bytes(out / LATENCY_DIR / f"{shard_name(ep.scene)}.json", json.dumps(ep.latencies).encode())
    return manifest


def read_latency(out: Path, episode: int) -> dict:
    """The render / perception latencies measured when ``episode`` was flown (NaN if not recorded)."""
    try:
        return json.loads((Path(out) / LATENCY_DIR / f"{shard_name(episode)}.json").read_text())
    except (FileNotFoundError, ValueError):
        return {"render": float("nan"), "perception": float("nan")}


def read_episode(out: Path, episode: int) -> tuple[dict, dict[str, np.ndarray]]:
    """(metrics, {trajectory, decisions}) of a finished episode (files checked against the manifest)."""
    shard = Path(out) / SHARDS_DIR / shard_name(episode)
    manifest = load_manifest(shard)
    if manifest is None:
        raise FileNotFoundError(f"{shard}: episode {episode} is not finished")
    for name in ("episode.json", "episode.npz"):
        if not file_matches_entry(shard / name, manifest["files"][name]):
            raise ValueError(f"{shard / name}: checksum mismatch (worldgen inspect --verify)")
    return json.loads((shard / "episode.json").read_text()), read_npz((shard / "episode.npz").read_bytes())
