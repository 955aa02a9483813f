"""Contact sheets: one PNG row per frame, columns rgb | depth | flow (colour wheel) | normals | instances.

Task scenes (gap / forest / dodge) add one column per task mask (gap_mask, imo_mask, free_mask: white on
black, over a dimmed copy of the RGB), with the frame's safe point drawn as a cross on the rgb tile.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .format import atomic_write_bytes

COLUMNS = ("rgb", "depth", "flow_fw", "normals", "instance")
MASK_COLUMNS = ("gap_mask", "imo_mask", "free_mask")  # shown only when a frame has them


def columns(frames: list[dict[str, np.ndarray]]) -> tuple[str, ...]:
    """The sheet's columns: the fixed five, then each task mask present in the first frame."""
    return COLUMNS + tuple(m for m in MASK_COLUMNS if frames and m in frames[0])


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
    out = np.stack([(h >> np.uint64(16)) & np.uint64(255), (h >> np.uint64(8)) & np.uint64(255),
                    h & np.uint64(255)], -1).astype(np.uint8)
    out[ids == 0] = 0
    return out


def frame_row(arrays: dict[str, np.ndarray], cols: tuple[str, ...] = COLUMNS) -> np.ndarray:
    h, w = next(a for a in arrays.values() if np.ndim(a) >= 2).shape[:2]
    tiles = []
    for col in cols:
        if col not in arrays:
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


def write_contact_sheet(frames: list[dict[str, np.ndarray]], path: str | Path) -> None:
    """Write the PNG atomically; header labels name the columns."""
    cols = columns(frames)
    rows = [frame_row(f, cols) for f in frames]
    width = rows[0].shape[1]
    header = np.full((18, width, 3), 255, np.uint8)
    tile_w = (width - 2 * (len(cols) - 1)) // len(cols)
    for k, col in enumerate(cols):
        cv2.putText(header, col, (k * (tile_w + 2) + 3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    gap = np.full((2, width, 3), 255, np.uint8)
    parts = [header]
    for r in rows:
        parts += [r, gap]
    sheet = np.concatenate(parts[:-1], axis=0)
    path = Path(path)
    ok, png = cv2.imencode(".png", sheet[..., ::-1])
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, png.tobytes())
