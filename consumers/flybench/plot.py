"""Top-down map of a benchmark (the thesis's fig. 2.4A): obstacles from the task keys, every flown path.

Drawn with OpenCV (already a dependency) into a PNG: obstacles grey (forest footprints, dodge throws'
flights, the gap wall with its holes' horizontal extents light), paths green (success), red (collision, with a dot
where it hit) or orange (timeout), start
and goal marked. Metres map to pixels with one scale for both axes; +x to the right, +y up.

Street episodes (the car) lie all over a city, so each is drawn in its own frame: its start at the
origin, heading +x; its road (the street camera's route) a light line and the obstacles within
:data:`STREET_NEAR` of it grey: the xy shadow of their faces that reach the car's collision sphere's
height band (a wall is its footprint's edge, a parked car its body at that height).
"""

from __future__ import annotations

import cv2
import numpy as np

from worldgen.format import png_bytes

PX_PER_M = 60
MARGIN = 0.8  # metres around the drawn content
STREET_NEAR = 15.0  # metres from a street route within which obstacles are drawn
COLOURS = {"goal": (60, 170, 60), "collision": (40, 40, 220), "timeout": (0, 150, 240)}  # BGR


def _local(world):
    """xy (N, 2) -> the map's frame: the world's own, or a street episode's (start at 0, heading +x)."""
    if world.kind != "street":
        return lambda xy: np.asarray(xy, np.float64)[..., :2]
    c, s = np.cos(world.start_yaw), np.sin(world.start_yaw)
    R = np.array([[c, -s], [s, c]])  # columns: the heading and its left
    return lambda xy: (np.asarray(xy, np.float64)[..., :2] - world.start[:2]) @ R


def _street_obstacles(world) -> list[np.ndarray]:
    """Triangles (T, 3, 2), map frame, of the street's obstacles near its route, in the car's height band."""
    to_map, out = _local(world), []
    lo, hi = world.ride_height - world.robot_radius, world.ride_height + world.robot_radius
    route = to_map(world.route)
    for o in world.scene.objects:
        if o.instance_id in world.exclude:
            continue
        v = o.mesh.vertices @ o.poses[0][:3, :3].T + o.poses[0][:3, 3]
        tri = v[o.mesh.faces]
        tri = tri[(tri[:, :, 2].max(axis=1) >= lo) & (tri[:, :, 2].min(axis=1) <= hi)]
        if len(tri) == 0:
            continue
        xy = to_map(tri)
        near = np.linalg.norm(xy.reshape(-1, 2)[:, None] - route[None], axis=2).min(axis=1).reshape(-1, 3)
        out.append(xy[near.min(axis=1) < STREET_NEAR])
    return out


def _extent(worlds, trajectories) -> tuple[np.ndarray, np.ndarray]:
    pts = [_local(w)(t[:, 1:3]) for w, t in zip(worlds, trajectories)]
    for w in worlds:
        pts.append(_local(w)(w.start[None, :2]))
        if w.goal is not None:
            pts.append(_local(w)(w.goal[None, :2]))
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
        if world.kind == "street":
            for tris in _street_obstacles(world):
                tris = np.clip(tris, lo, hi)  # what lies beyond the paths' extent is cut at its edge
                polys = [np.array([px(p) for p in t], np.int32) for t in tris]
                cv2.fillPoly(img, polys, (170, 170, 170))
                cv2.polylines(img, polys, True, (170, 170, 170), 2)  # vertical faces: their edge
            cv2.polylines(
                img,
                [np.array([px(p) for p in _local(world)(world.route)], np.int32)],
                False,
                (200, 200, 200),
                1,
                cv2.LINE_AA,
            )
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
    for world, tr, outcome in zip(worlds, trajectories, outcomes):
        c, path = COLOURS.get(outcome, (0, 0, 0)), _local(world)(tr[:, 1:3])
        cv2.polylines(img, [np.array([px(p) for p in path], np.int32)], False, c, 2, cv2.LINE_AA)
        if outcome == "collision":
            cv2.circle(img, px(path[-1]), 5, c, -1, cv2.LINE_AA)
    for world in worlds:
        to_map = _local(world)
        cv2.drawMarker(img, px(to_map(world.start)), (0, 0, 0), cv2.MARKER_TRIANGLE_UP, 14, 2)
        if world.goal is not None:
            cv2.drawMarker(img, px(to_map(world.goal)), (0, 0, 0), cv2.MARKER_STAR, 14, 2)
    return png_bytes(img[..., ::-1])  # drawn in OpenCV's BGR
