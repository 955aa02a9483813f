"""Top-down map of a benchmark (the thesis's fig. 2.4A): obstacles from the task keys, every flown path.

Drawn with OpenCV (already a dependency) into a PNG: obstacles grey (forest footprints, dodge throws'
flights, the gap wall with its holes' horizontal extents light), paths green (success), red (collision, with a dot where it hit) or orange (timeout), start
and goal marked. Metres map to pixels with one scale for both axes; +x to the right, +y up.
"""

from __future__ import annotations

import cv2
import numpy as np

PX_PER_M = 60
MARGIN = 0.8  # metres around the drawn content
COLOURS = {"goal": (60, 170, 60), "collision": (40, 40, 220), "timeout": (0, 150, 240)}  # BGR


def _extent(worlds, trajectories) -> tuple[np.ndarray, np.ndarray]:
    pts = [t[:, 1:3] for t in trajectories]
    for w in worlds:
        pts.append(w.start[None, :2])
        if w.goal is not None:
            pts.append(w.goal[None, :2])
        if w.kind == "gap":
            hw = w.scene.task.wall_half_size[0]
            pts.append(np.asarray(w.scene.task.wall_origin)[None, :2] + [[-hw, 0.0], [hw, 0.0]])
        for o in getattr(w.scene.task, "obstacles", []):
            pts.append(np.asarray(o.position)[None, :2] + [[-o.radius, -o.radius], [o.radius, o.radius]])
    allp = np.concatenate(pts)
    return allp.min(axis=0) - MARGIN, allp.max(axis=0) + MARGIN


def draw_paths(worlds, trajectories, outcomes) -> bytes:
    """PNG bytes of every path over the union of the episodes' obstacle maps."""
    lo, hi = _extent(worlds, trajectories)
    w, h = (np.ceil((hi - lo) * PX_PER_M)).astype(int) + 1
    img = np.full((h, w, 3), 255, np.uint8)
    px = lambda p: (int(round((p[0] - lo[0]) * PX_PER_M)), int(round((hi[1] - p[1]) * PX_PER_M)))  # noqa: E731
    for world in worlds:
        for o in getattr(world.scene.task, "obstacles", []):
            cv2.circle(img, px(o.position), max(1, int(round(o.radius * PX_PER_M))), (170, 170, 170), -1, cv2.LINE_AA)
        if world.kind == "gap":  # the wall's face line, each hole's horizontal extent cut out of it
            task = world.scene.task
            u, n = np.asarray(task.wall_axes[0]), np.asarray(task.wall_origin)
            hw = task.wall_half_size[0]
            cv2.line(img, px(n - hw * u), px(n + hw * u), (120, 120, 120), 4, cv2.LINE_AA)
            for hole in task.holes:
                a = (np.asarray(hole.polygon) - n) @ u
                cv2.line(img, px(n + a.min() * u), px(n + a.max() * u), (230, 230, 230), 4)
        for t in getattr(world.scene.task, "throws", []):
            p0, v0, g = (np.asarray(a, np.float64) for a in (t.launch_position, t.launch_velocity, t.gravity))
            s = np.linspace(0.0, max(t.closest_time - t.launch_time, 0.0) * 1.3, 30)[:, None]
            line = p0 + v0 * s + 0.5 * g * s * s
            cv2.polylines(img, [np.array([px(p) for p in line], np.int32)], False, (170, 170, 170), 2, cv2.LINE_AA)
    for tr, outcome in zip(trajectories, outcomes):
        c = COLOURS.get(outcome, (0, 0, 0))
        cv2.polylines(img, [np.array([px(p) for p in tr[:, 1:3]], np.int32)], False, c, 2, cv2.LINE_AA)
        if outcome == "collision":
            cv2.circle(img, px(tr[-1, 1:3]), 5, c, -1, cv2.LINE_AA)
    for world in worlds:
        cv2.drawMarker(img, px(world.start), (0, 0, 0), cv2.MARKER_TRIANGLE_UP, 14, 2)
        if world.goal is not None:
            cv2.drawMarker(img, px(world.goal), (0, 0, 0), cv2.MARKER_STAR, 14, 2)
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("flybench: PNG encoding failed")
    return png.tobytes()
