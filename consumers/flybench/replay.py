"""Replaying a flown episode: its task scene regenerated from the benchmark's dataset.json (a scene is a
pure function of (spec, index)) and rendered again at each perception step's recorded camera pose and
capture time, so any modality, or Cycles, can be seen along the path the policy flew. The shard keeps
only the depth the loop scored; a replay of it by the exact ray caster gives that depth back bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from worldgen.format import SHARDS_DIR, load_dataset_json, load_manifest, shard_name
from worldgen.spec import validate_data

from .runner import task_world
from .store import read_episode


def replay(
    out: str | Path, episode: int, modalities=("depth",), renderer: str | None = None
) -> Iterator[dict[str, np.ndarray]]:
    """The frames of ``episode`` of the benchmark folder ``out``, rendered again (``renderer``: the spec's
    ``render.renderer`` by default, e.g. ``"cycles"``), one per perception step, in the shard's order."""
    out = Path(out)
    meta = load_dataset_json(out)
    data = dict(meta["spec"])
    if renderer is not None:
        data["render"] = {**data.get("render", {}), "renderer": renderer}
    spec = validate_data(data, str(out / "dataset.json"))
    manifest = load_manifest(out / SHARDS_DIR / shard_name(episode))
    if manifest is None:
        raise FileNotFoundError(f"{out / SHARDS_DIR / shard_name(episode)}: episode {episode} is not finished")
    captured = read_episode(out, episode)[1]["captured"]
    world = task_world(spec, episode)
    for sample, t in zip(manifest["samples"], captured):
        pose = np.asarray(sample["metadata"]["camera_to_world"], np.float64)
        yield world.render(pose, float(t), modalities, seen=True)  # the ray caster unless Cycles was asked
