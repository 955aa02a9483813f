"""Contact sheets: one PNG row per frame, columns rgb | depth | flow (colour wheel) | normals | instances,
then the sensor outputs a camera has (SENSOR_COLUMNS): its ToF zones drawn over the image, event
frames (ON red, OFF blue) and stereo disparity.

:func:`spec_frames` and :func:`dataset_frames` pick a scene, a camera and frames of a spec (rendered
with its sensors, as the writer would) or of a dataset folder (read through worldgen.data).

Task scenes (gap / forest / dodge) add one column per task mask (gap_mask, imo_mask, free_mask: white on
black, over a dimmed copy of the RGB), with the frame's safe point drawn as a cross on the rgb tile.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .format import write_png

COLUMNS = ("rgb", "depth", "flow_fw", "normals", "instance")
MASK_COLUMNS = ("gap_mask", "imo_mask", "free_mask")  # task scenes: shown when the frames have them
TASK_MODALITIES = (*MASK_COLUMNS, "safe_point")
SENSOR_COLUMNS = ("tof", "event_frame", "disparity")  # shown when the camera has them
SHEET_MODALITIES = ("rgb", "depth", "flow_fw", "flow_fw_valid", "normals", "instance")
SENSOR_MODALITIES = ("tof_depth", "tof_status", "tof_zones", "event_frame", "disparity")


def mask_to_display(mask: np.ndarray, rgb: np.ndarray | None = None) -> np.ndarray:
    """Mask pixels white, the rest a quarter-bright copy of the RGB (black without one)."""
    base = (rgb_to_display(rgb) // 4) if rgb is not None else np.zeros(mask.shape + (3,), np.uint8)
    out = base.copy()
    out[mask.astype(bool)] = 255
    return out


def _mark(tile: np.ndarray, point) -> np.ndarray:
    if point is None or not np.all(np.isfinite(point)):
        return tile
    tile = np.ascontiguousarray(tile)
    u, v = (int(round(float(c) - 0.5)) for c in point)
    size = max(2, tile.shape[1] // 24)
    cv2.drawMarker(tile, (u, v), (255, 0, 255), cv2.MARKER_CROSS, size * 2, 1)
    return tile


def rgb_to_display(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB -> sRGB uint8."""
    x = np.clip(rgb, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return (srgb * 255 + 0.5).astype(np.uint8)


def depth_to_display(depth: np.ndarray) -> np.ndarray:
    """Inverse depth through a perceptual colour map; background black."""
    finite = np.isfinite(depth) & (depth > 0)
    out = np.zeros(depth.shape + (3,), np.uint8)
    if finite.any():
        inv = np.where(finite, 1.0 / np.where(finite, depth, 1.0), 0.0)
        lo, hi = inv[finite].min(), inv[finite].max()
        norm = (inv - lo) / (hi - lo) if hi > lo else np.ones_like(inv)
        colored = cv2.applyColorMap((norm * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
        out[finite] = colored[finite]
    return out


def flow_to_display(flow: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Middlebury-style colour wheel: hue = direction, saturation = magnitude / max magnitude."""
    u, v = flow[..., 0], flow[..., 1]
    mag = np.hypot(u, v)
    scale = max(float(mag.max()), 1e-6)
    hsv = np.zeros(flow.shape[:2] + (3,), np.uint8)
    hsv[..., 0] = ((np.arctan2(-v, -u) / np.pi + 1) * 90).astype(np.uint8) % 180
    hsv[..., 1] = np.clip(mag / scale * 255, 0, 255).astype(np.uint8)
    hsv[..., 2] = 255
    out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    if valid is not None:
        out[~valid.astype(bool)] = 0
    return out


def normals_to_display(normals: np.ndarray) -> np.ndarray:
    out = ((normals * 0.5 + 0.5) * 255).clip(0, 255).astype(np.uint8)
    out[np.all(normals == 0, axis=-1)] = 0
    return out


def ids_to_display(ids: np.ndarray) -> np.ndarray:
    """A fixed pseudo-random colour per id (id 0 black), stable across frames."""
    ids = ids.astype(np.uint64)
    h = (ids * np.uint64(2654435761)) & np.uint64(0xFFFFFF)
    out = np.stack(
        [(h >> np.uint64(16)) & np.uint64(255), (h >> np.uint64(8)) & np.uint64(255), h & np.uint64(255)], -1
    ).astype(np.uint8)
    out[ids == 0] = 0
    return out


def disparity_to_display(disparity: np.ndarray) -> np.ndarray:
    """Disparity through the depth colour map (near = large disparity = warm); no surface black."""
    d = np.asarray(disparity, dtype=np.float64)
    return depth_to_display(np.where(d > 0, 1.0 / np.where(d > 0, d, 1.0), np.inf))


def event_frame_to_display(counts: np.ndarray) -> np.ndarray:
    """ON counts red, OFF counts blue, on black; saturates at the 99th percentile of the counts."""
    counts = np.asarray(counts, dtype=np.float64)
    top = max(float(np.percentile(counts[counts > 0], 99)) if (counts > 0).any() else 1.0, 1.0)
    on, off = np.clip(counts[..., 0] / top, 0, 1), np.clip(counts[..., 1] / top, 0, 1)
    return (np.stack([on, 0.25 * np.minimum(on, off), off], axis=-1) * 255).astype(np.uint8)


def tof_overlay(image: np.ndarray, zones: np.ndarray, depth: np.ndarray, status: np.ndarray) -> np.ndarray:
    """The ToF's zones drawn over a camera image: each box coloured by its depth (valid zones), grey if not."""
    out = image.copy()
    valid = status == 5
    lo, hi = (float(depth[valid].min()), float(depth[valid].max())) if valid.any() else (0.0, 1.0)
    norm = np.clip((depth - lo) / (hi - lo) if hi > lo else np.full(depth.shape, 0.5), 0, 1)
    colours = cv2.applyColorMap((255 - norm * 255).astype(np.uint8).reshape(-1, 1), cv2.COLORMAP_TURBO)
    colours = colours.reshape(depth.shape + (3,))[..., ::-1]
    for i in range(zones.shape[0]):
        for j in range(zones.shape[1]):
            u0, v0, u1, v1 = (int(round(x)) for x in zones[i, j])
            colour = tuple(int(c) for c in colours[i, j]) if valid[i, j] else (128, 128, 128)
            cv2.rectangle(out, (u0, v0), (max(u1 - 1, u0), max(v1 - 1, v0)), colour, 1)
    return out


def sheet_columns(frames: list[dict[str, np.ndarray]]) -> tuple[str, ...]:
    """COLUMNS plus the sensor and task-mask columns the frames hold."""
    have = set().union(*(f.keys() for f in frames)) if frames else set()
    extra = [c for c in SENSOR_COLUMNS if (c in have if c != "tof" else {"tof_zones", "tof_depth"} <= have)]
    return COLUMNS + tuple(extra) + tuple(m for m in MASK_COLUMNS if m in have)


def frame_row(arrays: dict[str, np.ndarray], columns: tuple[str, ...] = COLUMNS) -> np.ndarray:
    h, w = next(a for k, a in arrays.items() if not k.startswith("tof_") and np.ndim(a) >= 2).shape[:2]
    tiles = []
    for col in columns:
        if col == "tof" and "tof_zones" in arrays:
            base = rgb_to_display(arrays["rgb"]) if "rgb" in arrays else np.full((h, w, 3), 40, np.uint8)
            tiles.append(tof_overlay(base, arrays["tof_zones"], arrays["tof_depth"], arrays["tof_status"]))
        elif col == "event_frame" and col in arrays:
            tiles.append(event_frame_to_display(arrays[col]))
        elif col == "disparity" and col in arrays:
            tiles.append(disparity_to_display(arrays[col]))
        elif col not in arrays:
            tiles.append(np.full((h, w, 3), 40, np.uint8))
        elif col == "rgb":
            tiles.append(_mark(rgb_to_display(arrays[col]), arrays.get("safe_point")))
        elif col in MASK_COLUMNS:
            tiles.append(mask_to_display(arrays[col], arrays.get("rgb")))
        elif col == "depth":
            tiles.append(depth_to_display(arrays[col]))
        elif col == "flow_fw":
            tiles.append(flow_to_display(arrays[col], arrays.get("flow_fw_valid")))
        elif col == "normals":
            tiles.append(normals_to_display(arrays[col]))
        else:
            tiles.append(ids_to_display(arrays[col]))
    gap = np.full((h, 2, 3), 255, np.uint8)
    row = [tiles[0]]
    for t in tiles[1:]:
        row += [gap, t]
    return np.concatenate(row, axis=1)


def write_contact_sheet(
    frames: list[dict[str, np.ndarray]],
    path: str | Path,
    columns: tuple[str, ...] | None = None,
    labels: list[str] | None = None,
) -> None:
    """Write the PNG atomically; header labels name the columns (default: :func:`sheet_columns`).

    ``labels`` (one per frame, e.g. "scene 2 cam0 frame 3") are written into each row's first tile.
    """
    columns = sheet_columns(frames) if columns is None else tuple(columns)
    rows = [frame_row(f, columns) for f in frames]
    for row, label in zip(rows, labels or []):
        cv2.putText(row, label, (3, row.shape[0] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    width = rows[0].shape[1]
    header = np.full((18, width, 3), 255, np.uint8)
    tile_w = (width - 2 * (len(columns) - 1)) // len(columns)
    for k, col in enumerate(columns):
        cv2.putText(header, col, (k * (tile_w + 2) + 3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    gap = np.full((2, width, 3), 255, np.uint8)
    parts = [header]
    for r in rows:
        parts += [r, gap]
    sheet = np.concatenate(parts[:-1], axis=0)
    write_png(path, sheet)


def parse_frames(text: str, available: int) -> list[int]:
    """``--frames``: ``N`` (the first N), ``a:b`` (a range) or ``i,j,k``; each must be < ``available``."""
    text = str(text).strip()
    try:
        if ":" in text:
            a, b = text.split(":", 1)
            picked = list(range(int(a or 0), int(b) if b else available))
        elif "," in text:
            picked = [int(x) for x in text.split(",") if x.strip()]
        else:
            n = int(text)
            if n < 1:
                raise ValueError
            picked = list(range(min(n, available)))
    except ValueError:
        raise ValueError(f"--frames: expected N, a:b or i,j,k, got {text!r}") from None
    bad = [f for f in picked if not 0 <= f < available]
    if bad or not picked:
        raise ValueError(f"--frames: frames {bad or picked} out of range (0..{available - 1})")
    return picked


def _camera_index(names: list[str], camera: str | int | None) -> int:
    if camera is None:
        return 0
    if str(camera).isdigit() and int(camera) < len(names):
        return int(camera)
    if camera in names:
        return names.index(camera)
    raise ValueError(f"--camera: no camera {camera!r} (cameras: {', '.join(names)})")


def spec_frames(spec, scene: int = 0, camera: str | int | None = None, frames: str = "4"):
    """(frames, labels) of one scene and camera of a spec, rendered with the camera's sensors."""
    from .generators import generate_scene
    from .renderers import make_renderer
    from .sensors.pipeline import render_camera

    if not 0 <= scene < spec.dataset.scenes:
        raise ValueError(f"--scene: {scene} out of range (the spec has {spec.dataset.scenes} scenes)")
    picked = parse_frames(frames, spec.dataset.frames)
    s = generate_scene(spec, scene)
    c = _camera_index([cam.name for cam in s.cameras], camera)
    outputs = set(SHEET_MODALITIES) - {"flow_fw_valid"} | set(spec.outputs.modalities())
    out = render_camera(spec, s, c, make_renderer(spec), outputs)
    return [out[f] for f in picked], [f"scene {scene} {s.cameras[c].name} frame {f}" for f in picked]


def dataset_frames(root, scene: int | None = None, camera: str | int | None = None, frames: str = "4"):
    """(frames, labels) of one scene (default: the first) and camera of a dataset folder."""
    from .data import WorldGenDataset
    from .format import load_dataset_json

    meta = load_dataset_json(root)
    names = [c["name"] for c in meta["cameras"]]
    cam = names[_camera_index(names, camera)]
    held = [
        m["name"] for m in next(c for c in meta["cameras"] if c["name"] == cam).get("modalities", meta["modalities"])
    ]
    wanted = [m for m in (*SHEET_MODALITIES, *SENSOR_MODALITIES, *TASK_MODALITIES) if m in held]
    ds = WorldGenDataset(root, wanted, cameras=[cam])
    scenes = sorted({r.scene for r in ds.items})
    scene = scenes[0] if scene is None else scene
    if scene not in scenes:
        raise ValueError(f"--scene: scene {scene} is not in a finished shard of {root} (scenes: {scenes})")
    items = {r.frame: k for k, r in enumerate(ds.items) if r.scene == scene}
    picked = parse_frames(frames, max(items) + 1)
    out = []
    for f in picked:
        sample = ds[items[f]]
        out.append({k: _to_numpy(k, sample[k].numpy()) for k in wanted})
    return out, [f"scene {scene} {cam} frame {f}" for f in picked]


def _to_numpy(name: str, a: np.ndarray) -> np.ndarray:
    """The loader's CHW image tensors back to HWC (arrays such as tof_zones are kept as they are)."""
    from .format import MODALITIES

    if MODALITIES[name].layout != "image":
        return a
    return a[0] if a.shape[0] == 1 else a.transpose(1, 2, 0)
