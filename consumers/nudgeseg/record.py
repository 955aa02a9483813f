"""Episodes on disk in the shard format for inspection and replay, and a contact sheet per episode.

An episode folder is a WorldGen dataset written by :func:`worldgen.interactive.write_episode` (one
shard per episode seed; docs/FORMAT.md "Interactive episodes"): the frames with their exact ground
truth, the actions (which replay the episode from its seed), and per sample NudgeSeg's own arrays:

- ``observation`` (uint8, H x W or H x W x 3): what the policy saw;
- ``policy_flow`` (float32, H x W x 2): the flow the policy used into this frame (ground truth with the
  injected error, or Ajna's), on the previous frame's pixels; zero for the reset;
- ``hypothesis`` (int32, H x W): NudgeSeg's label image after this step (0 = no object).

``episode.json``'s summary holds each step's reason, the nudge count and whether verification ended
the episode. Contact sheets are not data: they go to ``sheets/NNNNNN.png`` beside the shards.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from worldgen.format import shard_name, write_png
from worldgen.interactive import open_episodes
from worldgen.interactive import write_episode as write_shard

from .episode import Episode

SHEETS_DIR = "sheets"


def open_folder(out: str | Path, env, config: dict, seeds: list[int], max_nudges: int) -> list[int]:
    """Create or reopen an episode folder for this configuration; the seeds not yet written."""
    name = f"nudgeseg-{env.seq.name}-{config.get('method', 'nudgeseg')}"
    return open_episodes(out, env, name, config, seeds, max_nudges + 2)  # reset, camera move, nudges


def write_episode(out: str | Path, env, ep: Episode) -> dict:
    """Publish ``ep`` (just run in ``env``) as its shard; returns the manifest."""
    if len(ep.steps) != len(env.frames):
        raise ValueError(
            f"nudgeseg: the episode has {len(ep.steps)} steps but the environment logged "
            f"{len(env.frames)} frames (run it with record=True and write it before the next reset)"
        )
    extras = [
        {
            "observation": s.obs,
            "policy_flow": np.asarray(s.flow, np.float32),
            "hypothesis": np.asarray(s.hypothesis, np.int32),
        }
        for s in ep.steps
    ]
    summary = {
        "nudges": ep.nudges,
        "verified": ep.verified,
        "objects": ep.info["objects"],
        "reasons": [s.reason for s in ep.steps],
    }
    return write_shard(out, env, extras, summary)


def _colour(lab: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(7)
    pal = np.vstack([[0, 0, 0], rng.integers(60, 256, (max(int(lab.max()), 1), 3))]).astype(np.uint8)
    return pal[lab]


def _flow_rgb(flow: np.ndarray) -> np.ndarray:
    mag, ang = cv2.cartToPolar(flow[..., 0].astype(np.float32), flow[..., 1].astype(np.float32))
    hsv = np.zeros((*flow.shape[:2], 3), np.uint8)
    hsv[..., 0] = (ang * 90 / np.pi).astype(np.uint8)
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(mag * 255 / max(float(mag.max()), 1e-6), 0, 255).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def contact_sheet(ep: Episode, path: str | Path) -> Path:
    """One row per step: observation (with the nudge arrow) | flow | hypothesis | ground truth."""
    rows = []
    for s in ep.steps:
        img = s.obs if s.obs.ndim == 3 else np.repeat(s.obs[..., None], 3, -1)
        img = np.ascontiguousarray(img)
        if s.action.get("kind") == "nudge":
            (u, v), (du, dv), L = s.action["point"], s.action["direction"], s.action["length"]
            cv2.arrowedLine(img, (int(u), int(v)), (int(u + du * L), int(v + dv * L)), (255, 40, 40), 1, tipLength=0.3)
        gt = s.instance.copy()
        gt[gt <= 1] = 0
        rows.append(np.concatenate([img, _flow_rgb(s.flow), _colour(s.hypothesis), _colour(gt)], 1))
    sheet = np.concatenate(rows, 0)
    return write_png(path, sheet)


def sheet_path(out: str | Path, seed: int) -> Path:
    return Path(out) / SHEETS_DIR / f"{shard_name(seed)}.png"
