"""What the shard writer calls: render one camera of a scene and apply the sensors mounted on it.

For a camera this (1) renders the ``[outputs]`` modalities plus what its sensors need, through a padded
pinhole camera when its lens distorts (:mod:`.lens`); (2) adds disparity for a stereo camera; (3) renders
its ToF's own camera and adds the ToF outputs; (4) remaps everything through the lens and applies the
photometric sensor stage; (5) renders sub-frames and runs the event model for an event camera; (6) keeps
exactly the modalities listed for that camera in dataset.json. Nothing here writes files.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..format import MODALITIES, expand_outputs
from ..randomness import draw
from ..scene import Camera, Scene
from ..tasks import NEEDS as TASK_NEEDS
from ..tasks import TASK_MODALITIES, add_task_outputs
from . import events as ev
from . import noise, rig, stereo, timing, tof
from .lens import LensMapping

TOF_MODALITIES = ("tof_depth", "tof_status", "tof_histogram", "tof_zones")
# the realistic model's extra outputs: the exact reading as ground truth, both targets, timing
TOF_REALISTIC_MODALITIES = (
    "tof_exact",
    "tof_exact_status",
    "tof_targets",
    "tof_target_status",
    "tof_sigma",
    "tof_signal",
    "tof_time",
)
EVENT_MODALITIES = ("events_x", "events_y", "events_t", "events_p")
# sensor_rng purposes
_TOF_PARAMS, _TOF_FRAME, _LENS_NOISE, _EVENTS = 0, 1, 2, 3


def camera_modalities(spec, rc: rig.RigCamera, outputs=None) -> list[str]:
    """The modalities written for one camera, in file order: ``outputs`` (default the spec's) and its sensors'."""
    mods = expand_outputs(list(spec.outputs.modalities() if outputs is None else outputs))
    s = rc.sensor
    if rc.stereo is not None and s.disparity:
        mods.append("disparity")
    if rc.tof is not None:
        mods += list(TOF_MODALITIES) + (["tof_image"] if rc.tof.image else [])
        mods += list(TOF_REALISTIC_MODALITIES) if rc.tof.realistic is not None else []
    if s is not None and s.events is not None:
        mods += list(EVENT_MODALITIES)
        mods += ["event_frame"] if s.events.event_frames else []
        mods += ["event_voxel"] if s.events.voxel_bins else []
    mods += list(TASK_MODALITIES.get(spec.generator.kind, ()))
    return mods


def modality_shape(rc: rig.RigCamera, name: str, width: int, height: int) -> list[int]:
    t = rc.tof
    special = {
        "tof_depth": lambda: [t.zones, t.zones],
        "tof_status": lambda: [t.zones, t.zones],
        "tof_histogram": lambda: [t.zones, t.zones, t.bins],
        "tof_zones": lambda: [t.zones, t.zones, 4],
        "tof_exact": lambda: [t.zones, t.zones],
        "tof_exact_status": lambda: [t.zones, t.zones],
        "tof_targets": lambda: [t.zones, t.zones, tof.TARGETS],
        "tof_target_status": lambda: [t.zones, t.zones, tof.TARGETS],
        "tof_sigma": lambda: [t.zones, t.zones, tof.TARGETS],
        "tof_signal": lambda: [t.zones, t.zones, tof.TARGETS],
        "tof_time": lambda: [2],
        "event_voxel": lambda: [height, width, rc.sensor.events.voxel_bins],
        "safe_point": lambda: [2],
    }
    if name in special:
        return special[name]()
    if name in EVENT_MODALITIES:
        return [-1]
    return MODALITIES[name].shape(width, height)


def camera_entries(spec) -> list[dict]:
    """dataset.json's ``cameras``: name, size, extrinsics on the rig, sensors and the modalities with shapes."""
    out = []
    for rc in rig.rig_cameras(spec):
        w, h = rig.camera_size(spec, rc)
        s = rc.sensor
        entry = {
            "name": rc.name,
            "width": w,
            "height": h,
            "camera_to_rig": rc.camera_to_rig.tolist(),
            "modalities": [
                MODALITIES[m].describe(w, h, modality_shape(rc, m, w, h)) for m in camera_modalities(spec, rc)
            ],
        }
        if rc.stereo is not None:
            entry["stereo"] = dict(rc.stereo)
        if rc.tof is not None:
            entry["tof"] = {
                **rc.tof.model_dump(mode="json", exclude={"realistic"} if rc.tof.realistic is None else None),
                "bins": rc.tof.bins,
                "tof_to_camera": rig.extrinsic(rc.tof.position, rc.tof.rotation).tolist(),
            }
        if s is not None and s.lens is not None:
            entry["lens"] = s.lens.model_dump(mode="json")
        if s is not None and s.events is not None:
            entry["events"] = s.events.model_dump(mode="json")
        out.append(entry)
    return out


def _fx(cam: Camera, frame: int) -> float:
    K = cam.intrinsics(frame) if hasattr(cam, "intrinsics") else cam.K
    return float(K[0, 0])


def _check_lens(cam: Camera, lens) -> None:
    model = getattr(cam, "model", "pinhole")
    optical = lens.geometric or lens.chromatic_aberration or lens.vignetting
    if optical and model != "pinhole":
        raise ValueError(
            f"sensors: camera {cam.name!r}: distortion, chromatic aberration and vignetting need a "
            f"pinhole camera.model (got {model!r})"
        )
    if optical and getattr(cam, "K_frames", None) is not None:
        raise ValueError(f"sensors: camera {cam.name!r}: lens effects need fixed intrinsics (no fov_keyframes)")


def render_camera(spec, scene: Scene, c: int, renderer, outputs: set[str] | frozenset[str]) -> list[dict]:
    """One dict of arrays per frame for camera ``c``: the renderer's outputs with this camera's sensors applied."""
    cam = scene.cameras[c]
    try:
        rc = rig.find(spec, cam.name)
    except KeyError:  # a camera the generator made itself: no sensors on it
        return renderer.render(scene, c, outputs)
    s = rc.sensor
    lens = s.lens if s is not None else None
    evspec = s.events if s is not None else None
    wanted = camera_modalities(spec, rc, [m for m in spec.outputs.modalities() if m in outputs])
    need = set(outputs)
    mapping = None
    render_scene, ri = scene, c
    if lens is not None:
        _check_lens(cam, lens)
        mapping = LensMapping(lens, cam.K, cam.width, cam.height, spec.outputs.boundary_depth_jump)
        if not mapping.identity:
            need.add("depth")
            W, H, K = mapping.render_size()
            render_scene, ri = dataclasses.replace(scene, cameras=[dataclasses.replace(cam, width=W, height=H, K=K)]), 0
    if "disparity" in wanted:
        need.add("depth")
    if evspec is not None and evspec.subframes == "adaptive":
        need.add("flow_fw")
    task = any(m in TASK_MODALITIES.get(spec.generator.kind, ()) for m in wanted)
    if task:
        if mapping is not None and not mapping.identity:
            raise ValueError(f"sensors: camera {cam.name!r}: task masks and safe points need an undistorted lens")
        need.update(TASK_NEEDS)
    frames = renderer.render(render_scene, ri, need)
    render_cam = render_scene.cameras[ri]
    if task:
        add_task_outputs(render_scene, ri, frames)

    if "disparity" in wanted:
        for f, arrays in enumerate(frames):
            arrays["disparity"] = stereo.disparity(arrays["depth"], _fx(cam, f), rc.stereo["baseline"])
    if rc.tof is not None:
        _add_tof(spec, scene, cam, render_cam, rc.tof, renderer, frames)
    if mapping is not None:
        frames = [mapping.apply(a) for a in frames]
        for f, arrays in enumerate(frames):
            if "rgb" in arrays and noise.active(lens):
                rng = rig.sensor_rng(spec.dataset.seed, scene.index, cam.name, _LENS_NOISE, f)
                arrays["rgb"] = noise.sensor(arrays["rgb"], lens, rng)
    if evspec is not None:
        _add_events(spec, render_scene, ri, cam, evspec, mapping, renderer, frames)
    return [{m: a[m] for m in wanted} for a in frames]


def _add_tof(spec, scene: Scene, host: Camera, render_cam: Camera, t, renderer, frames: list[dict]) -> None:
    if t.realistic is not None:
        return _add_realistic_tof(spec, scene, host, render_cam, t, renderer, frames)
    tof_cam = rig.tof_camera(t, host)
    depth = renderer.render(dataclasses.replace(scene, cameras=[tof_cam]), 0, {"depth"})
    prng = rig.sensor_rng(spec.dataset.seed, scene.index, t.name, _TOF_PARAMS)
    sigma, zone_p, frame_p = (float(draw(v, prng)) for v in (t.noise_sigma, t.zone_dropout, t.frame_dropout))
    rects = tof.zone_rectangles(t, tof_cam, host)
    index = tof.zone_index_image(t, tof_cam, render_cam) if t.image else None
    for f, arrays in enumerate(frames):
        rng = rig.sensor_rng(spec.dataset.seed, scene.index, t.name, _TOF_FRAME, f)
        reading = tof.read(depth[f]["depth"], t, sigma, zone_p, frame_p, rng)
        arrays.update(reading)
        arrays["tof_zones"] = rects
        if index is not None:
            arrays["tof_image"] = tof.paint(reading["tof_depth"], index)


def _tof_render_at(scene: Scene, times: np.ndarray, renderer, need: set[str]) -> list[dict]:
    """The ToF camera (``scene.cameras[0]``) rendered at each time (seconds since frame 0): a recorded frame
    directly, a time between frames f and f+1 from :func:`timing.interval_scene` (interpolated poses)."""
    out = []
    for t in times:
        x = float(t) * scene.fps
        f = min(int(np.floor(x + 1e-9)), scene.frames - 1)
        s = x - f
        if s <= 1e-9 or f == scene.frames - 1:
            sub = dataclasses.replace(
                scene,
                frames=1,
                objects=[
                    dataclasses.replace(
                        o, poses=o.poses[f : f + 1], visible=None if o.visible is None else o.visible[f : f + 1]
                    )
                    for o in scene.objects
                ],
                cameras=[dataclasses.replace(scene.cameras[0], poses=scene.cameras[0].poses[f : f + 1])],
            )
        else:
            sub = timing.interval_scene(scene, 0, f, np.array([s]))
        out.append(renderer.render(sub, 0, need)[0])
    return out


def _add_realistic_tof(spec, scene: Scene, host: Camera, render_cam: Camera, t, renderer, frames: list[dict]) -> None:
    """The realistic model: each camera frame carries the sensor's latest completed reading (at the sensor's
    own rate, scene sampled mid-integration) and, as ground truth, the exact reading at the frame's time."""
    r = t.realistic
    tof_cam = rig.tof_camera(t, host)
    tof_scene = dataclasses.replace(scene, cameras=[tof_cam])
    exact = renderer.render(tof_scene, 0, {"depth"})
    prng = rig.sensor_rng(spec.dataset.seed, scene.index, t.name, _TOF_PARAMS)
    ambient, zone_p, frame_p = (float(draw(v, prng)) for v in (r.ambient, t.zone_dropout, t.frame_dropout))
    rects = tof.zone_rectangles(t, tof_cam, host)
    index = tof.zone_index_image(t, tof_cam, render_cam) if t.image else None
    materials = {o.instance_id: o.material for o in scene.objects}
    k, mid = tof.reading_times(scene.frames, scene.fps, r.rate(t.zones))
    readings: dict[int, dict] = {}
    for kk, tm in sorted(set(zip(k.tolist(), mid.tolist()))):
        (a,) = _tof_render_at(tof_scene, np.array([tm]), renderer, {"depth", "normals", "instance"})
        gain = tof.ray_gain(a["normals"], a["instance"], materials, tof_cam.K, r.specular_ratio)
        rng = rig.sensor_rng(spec.dataset.seed, scene.index, t.name, _TOF_FRAME, kk)
        readings[kk] = tof.read_realistic(a["depth"], gain, t, ambient, zone_p, frame_p, rng)
    rate = r.rate(t.zones)
    for f, arrays in enumerate(frames):
        reading = readings[int(k[f])]
        arrays.update(reading)
        arrays.update(tof.exact_reading(exact[f]["depth"], t))
        arrays["tof_time"] = np.array([mid[f], f / scene.fps - k[f] / rate], dtype=np.float64)
        arrays["tof_zones"] = rects
        if index is not None:
            arrays["tof_image"] = tof.paint(reading["tof_depth"], index)


def event_stream(
    scene: Scene, ri: int, e, renderer, rng: np.random.Generator, counts: list[int], mapping: LensMapping | None = None
) -> list[tuple[np.ndarray, ...]]:
    """Events ``(x, y, t, p)`` of each frame interval [f, f+1] (``counts[f]`` sub-steps), one tuple per frame.

    Sub-frames are rendered by ``renderer`` from :func:`timing.interval_scene` (rgb only), seen through the
    lens mapping if given; the last frame has no interval and gets empty arrays.
    """

    def logs(sub: Scene) -> list[np.ndarray]:
        out = []
        for a in renderer.render(sub, 0, {"rgb"}):
            rgb = mapping.rgb(a["rgb"]) if mapping is not None else a["rgb"]
            out.append(ev.log_intensity(rgb, e.log_eps))
        return out

    F, fps = scene.frames, scene.fps
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int8))
    if F < 2:
        return [empty] * F
    sim = ev.EventSimulator(e, logs(timing.interval_scene(scene, ri, 0, np.zeros(1)))[0], 0.0, rng)
    out = []
    for f in range(F - 1):
        s = np.arange(1, counts[f] + 1) / counts[f]
        parts = [sim.step(L, (f + sk) / fps) for sk, L in zip(s, logs(timing.interval_scene(scene, ri, f, s)))]
        out.append(tuple(np.concatenate(v) for v in zip(*parts)))
    return out + [empty]


def _add_events(spec, scene: Scene, ri: int, cam: Camera, e, mapping, renderer, frames: list[dict]) -> None:
    """Events of each frame interval [f, f+1] go to frame f (the last frame has none)."""
    F = scene.frames
    if e.subframes == "adaptive":  # from the exact flow, after the lens (it can stretch motion)
        counts = timing.adaptive_counts(
            [a.get("flow_fw") for a in frames[:-1]],
            [a.get("flow_fw_valid") for a in frames[:-1]],
            e.max_pixel_motion,
            e.max_subframes,
        )
    else:
        counts = [e.subframes] * (F - 1)
    rng = rig.sensor_rng(spec.dataset.seed, scene.index, cam.name, _EVENTS)
    stream = event_stream(scene, ri, e, renderer, rng, counts, mapping)
    H, W, fps = cam.height, cam.width, scene.fps
    for f, (arrays, (x, y, t, p)) in enumerate(zip(frames, stream)):
        arrays.update(ev.to_arrays(x, y, t, p))
        if e.event_frames:
            arrays["event_frame"] = ev.event_frame(x, y, p, W, H)
        if e.voxel_bins:
            arrays["event_voxel"] = ev.voxel_grid(x, y, t, p, f / fps, (f + 1) / fps, e.voxel_bins, W, H)
