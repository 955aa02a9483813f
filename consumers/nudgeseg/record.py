"""Episodes on disk for inspection and replay, and a contact sheet of one episode's hypotheses.

An episode folder holds ``episode_<seed>.npz`` (per step: the observation, the policy's flow, the
hypothesis label image and the ground-truth instance image) and ``episode_<seed>.json`` (the actions
in order, which replay the episode in ``PileEnv`` from its seed, the reason for each, and the SHA-256
of the NPZ). Both files are written atomically; the JSON is written last, so an episode whose JSON
exists is complete.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import cv2
import numpy as np

from worldgen.format import atomic_write_bytes

from .episode import Episode


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in np.asarray(x, dtype=object).tolist()] if isinstance(x, np.ndarray) \
            else [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def write_episode(ep: Episode, folder: str | Path, seed: int, meta: dict) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, obs=np.stack([s.obs for s in ep.steps]),
                        flow=np.stack([s.flow for s in ep.steps]).astype(np.float32),
                        hypothesis=np.stack([s.hypothesis for s in ep.steps]),
                        instance=np.stack([s.instance for s in ep.steps]))
    data = buf.getvalue()
    npz = folder / f"episode_{seed:06d}.npz"
    atomic_write_bytes(npz, data)
    doc = dict(meta, seed=seed, nudges=ep.nudges, verified=ep.verified, objects=ep.info["objects"],
               steps=[dict(action=_jsonable(s.action), reason=s.reason) for s in ep.steps],
               npz=npz.name, sha256=hashlib.sha256(data).hexdigest())
    out = folder / f"episode_{seed:06d}.json"
    atomic_write_bytes(out, (json.dumps(doc, indent=1) + "\n").encode())
    return out


def read_episode(path: str | Path) -> tuple[dict, dict]:
    """(json document, arrays) of a recorded episode; the NPZ's checksum is verified."""
    path = Path(path)
    doc = json.loads(path.read_text())
    data = (path.parent / doc["npz"]).read_bytes()
    if hashlib.sha256(data).hexdigest() != doc["sha256"]:
        raise ValueError(f"{path.parent / doc['npz']}: checksum mismatch (altered or truncated)")
    with np.load(io.BytesIO(data)) as z:
        return doc, {k: z[k] for k in z.files}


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
            cv2.arrowedLine(img, (int(u), int(v)), (int(u + du * L), int(v + dv * L)), (255, 40, 40), 1,
                            tipLength=0.3)
        gt = s.instance.copy()
        gt[gt <= 1] = 0
        rows.append(np.concatenate([img, _flow_rgb(s.flow), _colour(s.hypothesis), _colour(gt)], 1))
    sheet = np.concatenate(rows, 0)
    path = Path(path)
    ok, png = cv2.imencode(".png", sheet[..., ::-1])
    if not ok:
        raise ValueError(f"{path}: could not encode the contact sheet")
    atomic_write_bytes(path, png.tobytes())
    return path
