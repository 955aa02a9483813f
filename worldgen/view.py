"""3-D view of one scene of a spec or a dataset (pyvista): how users debug a spec before rendering.

Shows the scene's meshes at frame 0 coloured by semantic class, every camera's frustum along its
trajectory (at FRUSTUM_FRAMES frames at most, evenly spaced), each ToF's field of view on the
camera that carries it, the paths of objects that move (thrown objects, fragments, cars) and, for
the city generator, the OSM building footprints as outlines on the ground.

A dataset is viewed through the spec recorded in its dataset.json (read with
:func:`worldgen.format.load_dataset_json`): scenes are pure functions of (spec, index), so the
scene regenerates exactly. Output: an off-screen PNG (``out``), an interactive HTML page
(``html``, needs pyvista's trame backend) or a window (needs a display).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .camera_models import unproject
from .scene import Camera, Scene

FRUSTUM_FRAMES = 12  # frustums per camera trajectory, at most
CAMERA_COLOUR, TOF_COLOUR, PATH_COLOUR, FOOTPRINT_COLOUR = "#1f77b4", "#ff7f0e", "#d62728", "#444444"
MOVING = 1e-3  # metres: an object whose frame-to-frame path is longer moves


@dataclass(frozen=True)
class ViewSummary:
    """What a view drew (tests and the command's one-line report read it)."""

    target: str  # the PNG / HTML written, or "window"
    meshes: int
    frustums: int  # camera frustums (cameras x trajectory frames)
    tof_frustums: int
    paths: int
    footprints: int

    def __str__(self) -> str:
        return (
            f"{self.target}: {self.meshes} meshes, {self.frustums} camera frustums, {self.tof_frustums} ToF fields "
            f"of view, {self.paths} object paths, {self.footprints} footprints"
        )


def frustum_frames(frames: int) -> list[int]:
    """The frames at which a trajectory's frustums are drawn."""
    if frames <= FRUSTUM_FRAMES:
        return list(range(frames))
    return sorted({int(round(x)) for x in np.linspace(0, frames - 1, FRUSTUM_FRAMES)})


def frustum_lines(cam: Camera, frame: int, depth: float) -> np.ndarray:
    """(8, 2, 3) world segments: apex to the four image corners at ``depth``, and the far rectangle."""
    W, H = cam.width, cam.height
    corners = np.array([[0.5, 0.5], [W - 0.5, 0.5], [W - 0.5, H - 0.5], [0.5, H - 0.5]])
    origins, dirs, valid = unproject(cam.model, cam.intrinsics(frame), corners, cam.max_angle)
    if not valid.all():  # a fisheye's corners lie outside its image circle: use the edge midpoints
        mids = np.array([[0.5, H / 2], [W / 2, 0.5], [W - 0.5, H / 2], [W / 2, H - 0.5]])
        origins, dirs, _ = unproject(cam.model, cam.intrinsics(frame), mids, cam.max_angle)
    far = origins + dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * depth
    P = cam.poses[frame]
    apex = P[:3, 3]
    world = far @ P[:3, :3].T + apex
    segs = [(apex if cam.model != "orthographic" else o @ P[:3, :3].T + apex, w) for o, w in zip(origins, world)]
    segs += [(world[k], world[(k + 1) % 4]) for k in range(4)]
    return np.array(segs)


def scene_and_spec(source, scene: int = 0, overrides=()):
    """(spec, Scene) for a spec file or a dataset folder (via the spec its dataset.json records)."""
    from .generators import generate_scene
    from .validate import load_checked_spec

    path = Path(source)
    if path.is_dir():
        from .format import load_dataset_json
        from .spec.loading import validate_data

        spec = validate_data(load_dataset_json(path)["spec"], str(path / "dataset.json"))
    else:
        spec = load_checked_spec(path, list(overrides))
    if not 0 <= scene < spec.dataset.scenes:
        raise ValueError(f"--scene: {scene} out of range (the spec has {spec.dataset.scenes} scenes)")
    return spec, generate_scene(spec, scene)


def class_colours(n: int) -> np.ndarray:
    """(n, 3) floats: a fixed, distinct colour per semantic class (the preview's id colours)."""
    from .preview import ids_to_display

    return ids_to_display(np.arange(n)).astype(np.float64) / 255.0


def build_plotter(spec, scene: Scene, off_screen: bool, window_size=(800, 600)):
    """A pyvista Plotter holding the view; returns (plotter, ViewSummary counts without target)."""
    import pyvista as pv

    from .renderers.cycles.lighting import scene_scale
    from .sensors import rig

    plotter = pv.Plotter(off_screen=off_screen, window_size=window_size)
    plotter.set_background("white")
    colours = class_colours(len(scene.class_names))
    for k, name in enumerate(scene.class_names):
        if name in ("background", "ground"):
            colours[k] = (0.82, 0.82, 0.8)
    focus = [cam.poses[:, :3, 3] for cam in scene.cameras]
    scale = scene_scale(scene, 0)
    for o in scene.objects:
        if len(o.mesh.faces) == 0 or not o.visible_at(0):
            continue
        world = o.mesh.copy().apply_transform(o.poses[0])
        if float(np.ptp(world.vertices, axis=0).max()) < 2 * scale:  # frame the view on the scene, not its ground
            focus.append(world.bounds)
        plotter.add_mesh(pv.wrap(world), color=tuple(colours[o.semantic_class]), smooth_shading=o.smooth)
    depth = 0.25 * scale
    frustums = tofs = 0
    for cam in scene.cameras:
        try:
            tof_sensor = rig.find(spec, cam.name).tof
        except KeyError:
            tof_sensor = None
        tof_cam = rig.tof_camera(tof_sensor, cam) if tof_sensor is not None else None
        for f in frustum_frames(scene.frames):
            plotter.add_mesh(_segments(pv, frustum_lines(cam, f, depth)), color=CAMERA_COLOUR, line_width=2)
            frustums += 1
            if tof_cam is not None:
                plotter.add_mesh(
                    _segments(pv, frustum_lines(tof_cam, f, min(depth * 1.5, tof_sensor.max_range))),
                    color=TOF_COLOUR,
                    line_width=2,
                )
                tofs += 1
        path = cam.poses[:, :3, 3]
        if scene.frames > 1:
            plotter.add_mesh(pv.lines_from_points(path), color=CAMERA_COLOUR, line_width=1)
    paths = 0
    for o in scene.objects:
        track = o.poses[:, :3, 3]
        shown = track if o.visible is None else track[o.visible]
        if len(shown) > 1 and np.linalg.norm(np.diff(shown, axis=0), axis=1).sum() > MOVING:
            plotter.add_mesh(pv.lines_from_points(shown), color=PATH_COLOUR, line_width=3)
            paths += 1
    footprints = _footprints(pv, plotter, spec)
    plotter.add_axes()
    plotter.camera_position = "iso"
    pts = np.concatenate(focus)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    plotter.reset_camera(bounds=(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]))
    meshes = sum(1 for o in scene.objects if len(o.mesh.faces) and o.visible_at(0))
    return plotter, dict(meshes=meshes, frustums=frustums, tof_frustums=tofs, paths=paths, footprints=footprints)


def _segments(pv, segs: np.ndarray):
    pts = segs.reshape(-1, 3)
    lines = np.hstack([[2, 2 * k, 2 * k + 1] for k in range(len(segs))])
    return pv.PolyData(pts, lines=lines)


def _footprints(pv, plotter, spec) -> int:
    """The city's OSM building footprints as outlines 0.2 m above the ground; 0 for other generators."""
    if spec.generator.kind != "city":
        return 0
    from .generators.city import city_map
    from .generators.city.polygons import parts

    m = city_map(spec.generator.city)
    rings = []
    for _, _, _, poly in m.footprints:
        for piece in parts(poly):
            xy = np.asarray(piece.exterior.coords)
            rings.append(np.column_stack([xy, np.full(len(xy), 0.2)]))
    if rings:
        pts = np.concatenate(rings)
        cells, k = [], 0
        for r in rings:
            cells += [len(r), *range(k, k + len(r))]
            k += len(r)
        plotter.add_mesh(pv.PolyData(pts, lines=np.asarray(cells)), color=FOOTPRINT_COLOUR, line_width=1)
    return len(rings)


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def view(
    source,
    scene: int = 0,
    out: str | None = None,
    html: str | None = None,
    overrides=(),
    interactive: bool = False,
    window_size=(800, 600),
) -> ViewSummary:
    """Draw scene ``scene`` of ``source``; write ``out`` (PNG, atomically) / ``html``, or open a window."""
    spec, s = scene_and_spec(source, scene, overrides)
    if html is not None:
        try:
            import trame  # noqa: F401  (pyvista's HTML export needs its trame backend)
        except ImportError:
            raise ValueError("--html needs pyvista's trame backend (pip install 'pyvista[jupyter]')") from None
    if interactive and not has_display():
        raise ValueError("no display for an interactive window: pass --out view.png (off-screen) instead")
    plotter, counts = build_plotter(spec, s, off_screen=not interactive, window_size=window_size)
    target = "window"
    if out is not None:
        from .format import write_png

        write_png(out, plotter.screenshot(None, return_img=True)[..., :3])
        target = str(out)
    if html is not None:
        plotter.export_html(html)
        target = str(html) if out is None else f"{out}, {html}"
    if interactive:
        plotter.show()
    plotter.close()
    return ViewSummary(target, **counts)
