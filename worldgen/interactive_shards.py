"""Interactive episodes in the shard format: one shard per episode of a :class:`~worldgen.interactive.PileEnv`.

An episode folder is a WorldGen dataset (docs/FORMAT.md "Interactive episodes"): ``dataset.json``
describes one camera, ``pile``, with ``rgb``, ``depth``, ``instance``, ``flow_fw`` and ``flow_fw_valid``,
and one shard per episode (``shards/NNNNNN`` = the episode of seed N = scene N). Sample k is the
frame after the k-th action (k = 0: the reset), with the exact ground truth the environment rendered,
its flow to frame k + 1 (the motion the next action caused; the last frame's is zero and invalid) and
the usual per-frame metadata; a consumer adds its own per-frame arrays (a policy's flow, its
hypotheses) to the sample NPZs. ``episode.json`` holds the seed, the environment's configuration and
the actions, which replay the episode (:func:`worldgen.interactive.replay`), plus the consumer's
summary. Shards are published by :func:`worldgen.writer.publish_shard` like every shard: atomic,
checksummed, and a rerun keeps a finished episode as it is.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from . import __version__
from .format import (
    FORMAT_VERSION,
    MODALITIES,
    SHARDS_DIR,
    file_matches_entry,
    load_dataset_json,
    load_manifest,
    read_npz,
    sample_stem,
    shard_name,
    write_frame,
)
from .spec import canonical_json
from .writer import frame_metadata, index_shard, prepare, publish_shard, sample_entry

CAMERA = "pile"
EPISODE_MODALITIES = ("rgb", "depth", "instance", "flow_fw", "flow_fw_valid")


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def episodes_metadata(env, name: str, config: dict, seeds: list[int], max_frames: int) -> dict:
    """dataset.json of an episode folder: the environment's and the consumer's ``config`` identify it."""
    w, h = env.width, env.height
    ident = {"environment": env.config(), "consumer": _jsonable(config), "seeds": [int(s) for s in seeds]}
    mods = [MODALITIES[m].describe(w, h) for m in EPISODE_MODALITIES]
    return {
        "format_version": FORMAT_VERSION,
        "worldgen_version": __version__,
        "name": name,
        "spec": {"interactive": ident, "outputs": {"compression": "none"}},  # write_frame's default codec
        "spec_sha256": hashlib.sha256(canonical_json(ident).encode()).hexdigest(),
        "fps": 1.0,  # one sample per action; the simulated time between actions is not fixed
        "frames_per_scene": int(max_frames),  # at most: an episode ends when its policy stops
        "cameras": [{"name": CAMERA, "width": w, "height": h, "camera_to_rig": np.eye(4).tolist(), "modalities": mods}],
        "class_names": ["background", "table", "object"],
        "modalities": mods,
        "shards": [{"id": shard_name(int(s)), "scenes": [int(s)], "samples": None} for s in seeds],
        "interactive": ident,
    }


def open_episodes(out: str | Path, env, name: str, config: dict, seeds: list[int], max_frames: int) -> list[int]:
    """Create or reopen the episode folder ``out`` (refusing another configuration's); the seeds still to run."""
    out = Path(out)
    prepare(out, episodes_metadata(env, name, config, seeds, max_frames))
    return [s for s in seeds if load_manifest(out / SHARDS_DIR / shard_name(int(s))) is None]


def _episode_scene(env):
    """The episode as a scene: one frame per logged frame, the camera and the objects where they were."""
    f0 = env.frames[0]
    scene = env._scene(f0["poses"], f0["poses"], f0["camera_pose"], f0["camera_pose"])
    n = len(env.frames)
    objects = [
        dataclasses.replace(
            o,
            poses=np.stack([o.poses[0]] * n)
            if o.instance_id == 1
            else np.stack([fr["poses"][o.instance_id] for fr in env.frames]),
        )
        for o in scene.objects
    ]
    cam = dataclasses.replace(scene.cameras[0], name=CAMERA, poses=np.stack([fr["camera_pose"] for fr in env.frames]))
    return dataclasses.replace(
        scene, index=int(env.seed), seed=int(env.seed), fps=1.0, frames=n, objects=objects, cameras=[cam]
    )


def write_episode(
    out: str | Path, env, extras: list[dict[str, np.ndarray]] | None = None, summary: dict | None = None
) -> dict:
    """Publish the episode logged in ``env.frames`` as shard ``env.seed``; returns the manifest.

    ``extras[k]`` are the consumer's arrays for frame k (added to the sample's NPZ; they must not
    shadow the format's keys), ``summary`` goes into ``episode.json``.
    """
    out = Path(out)
    frames = env.frames
    if not frames or env.seed is None:
        raise ValueError("write_episode: the environment has no episode (reset it with a seed first)")
    if extras is not None and len(extras) != len(frames):
        raise ValueError(f"write_episode: {len(extras)} extras for {len(frames)} frames")
    scene = _episode_scene(env)
    seed = int(env.seed)

    def fill(tmp: Path, seal) -> list[dict]:
        samples = []
        for k, fr in enumerate(frames):
            meta = frame_metadata(scene, 0, k)
            extra = {} if extras is None else extras[k]
            clash = sorted(set(extra) & (set(meta) | set(MODALITIES)))
            if clash:
                raise ValueError(f"write_episode: extra arrays {clash} shadow the format's keys")
            meta.update({key: np.asarray(v) for key, v in extra.items()})
            arrays = {m: fr[m] for m in EPISODE_MODALITIES}
            arrays["instance"] = np.asarray(fr["instance"], np.uint32)
            names = write_frame(tmp, sample_stem(seed, CAMERA, k), arrays, meta)
            samples.append(sample_entry(meta, names))
            seal(names)
        doc = {
            "seed": seed,
            "environment": env.config(),
            "actions": [_jsonable(fr["action"]) for fr in frames[1:]],
            "summary": _jsonable(summary or {}),
        }
        (tmp / "episode.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        return samples

    manifest = publish_shard(out, shard_name(seed), [seed], load_dataset_json(out)["spec_sha256"], fill)
    index_shard(out, seed, manifest)
    return manifest


def read_episode(out: str | Path, seed: int) -> tuple[dict, list[dict[str, np.ndarray]]]:
    """(episode.json, each sample's NPZ arrays) of a finished episode, every file checked against the manifest."""
    shard = Path(out) / SHARDS_DIR / shard_name(int(seed))
    manifest = load_manifest(shard)
    if manifest is None:
        raise FileNotFoundError(f"{shard}: episode {seed} is not finished")
    files = manifest["files"]

    def checked(name: str) -> bytes:
        if not file_matches_entry(shard / name, files[name]):
            raise ValueError(f"{shard / name}: checksum mismatch (worldgen inspect --verify)")
        return (shard / name).read_bytes()

    doc = json.loads(checked("episode.json"))
    samples = [read_npz(checked(f"{sample_stem(int(seed), CAMERA, s['frame'])}.npz")) for s in manifest["samples"]]
    return doc, samples
