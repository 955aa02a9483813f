"""Photoreal renderer: Blender Cycles through bpy, with ground truth from Cycles' own passes.

``CyclesRenderer.render(scene, camera, modalities)`` has the contract of the ray-cast renderer
(same keys, dtypes and conventions, docs/FORMAT.md): it resets Blender, builds the Blender scene
from the scene model (:mod:`.build`, :mod:`.materials`, :mod:`.lighting`), renders every frame with
Cycles into a private temp folder that is always removed (:mod:`.process`) and converts the
passes (:mod:`.passes`): Depth → depth, the normal AOV → camera-frame normals, Vector → flow with our signs,
Object/Material Index → uint32 instance ids; semantic ids come from the scene's object classes and
the boundary from the same function as the ray-cast path.

Ground-truth passes take depth and ids from each pixel's first sample and normals and motion from
all samples, all at the pixel-filter's sample positions. The default pixel filter is a 0.01-pixel
Blackman-Harris, so every sample sits within 0.005 px of the pixel centre (the ray-cast convention;
a box would not do: Cycles' box filter ignores its width and spreads samples over the whole pixel,
which measurably blurs the averaged normal and motion passes) and one render gives both
RGB and exact-position GT (RGB then has no anti-aliasing). When the RGB settings would corrupt the
GT passes (a wider filter, depth of field, motion blur, fog or rain) the renderer makes a second,
one-sample render of the same Blender scene with those switched off, for the GT passes only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from worldgen.camera_models import pixel_centres, unproject
from worldgen.randomness import scene_rng
from worldgen.renderers.common import MODALITIES, motion_transforms, occlusion_boundary
from worldgen.scene import Scene

from . import build, city_looks, lighting, materials, passes, process
from .lighting import LightingOptions
from .materials import MaterialOptions

STREAM_MATERIALS, STREAM_WEATHER = 40, 41  # scene random streams owned by this renderer
GT_FILTER_WIDTH = 0.01  # pixels: Blender's minimum; samples sit at the pixel centre


@dataclass(frozen=True)
class CyclesSettings:
    """Render quality and look (plain data, from ``[render.cycles]``)."""

    samples: int = 16
    adaptive_threshold: float = 0.0  # 0: adaptive sampling off
    denoiser: str = "openimagedenoise"  # none | openimagedenoise | optix
    device: str = "cpu"  # cpu | cuda | optix
    fast_gi: bool = False
    max_bounces: int = 8
    filter_width: float = GT_FILTER_WIDTH
    seed: int = 0  # mixed with the scene seed and index
    motion_blur: float = 0.0  # shutter, in frames; 0 = off
    threads: int = 0  # 0: all cores
    persistent_data: bool = False  # True keeps Cycles data between frames but freezes the animated seed
    lighting: LightingOptions = field(default_factory=LightingOptions)
    materials: MaterialOptions = field(default_factory=MaterialOptions)


def settings_from_spec(cycles) -> CyclesSettings:
    """CyclesSettings from a validated ``worldgen.spec.CyclesSpec`` (``[render.cycles]``)."""
    lit, mat = cycles.lighting, cycles.materials
    lighting_options = LightingOptions(
        preset=lit.preset,
        weather=lit.weather,
        sky=lit.sky,
        hdri=lit.hdri,
        hdri_strength=lit.hdri_strength,
        fog_density=lit.fog_density,
        rain_drops=lit.rain_drops,
        sun_keyframes=tuple(
            lighting.SunKey(k.frame, k.elevation, k.azimuth, k.power, k.temperature) for k in lit.sun_keyframes
        ),
    )
    material_options = MaterialOptions(
        procedural=mat.procedural,
        photo=mat.photo,
        photo_folder=mat.photo_folder,
        displacement=tuple(mat.displacement),
        normal_strength=tuple(mat.normal_strength),
        noise_sigma=mat.noise_sigma,
        map_size=mat.map_size,
    )
    return CyclesSettings(
        samples=cycles.samples,
        adaptive_threshold=cycles.adaptive_threshold,
        denoiser=cycles.denoiser,
        device=cycles.device,
        fast_gi=cycles.fast_gi,
        max_bounces=cycles.max_bounces,
        filter_width=cycles.filter_width,
        seed=cycles.seed,
        motion_blur=cycles.motion_blur,
        threads=cycles.threads,
        lighting=lighting_options,
        materials=material_options,
    )


def select_device(bpy, device: str) -> None:
    """CPU, or a CUDA/OptiX GPU through Cycles' preferences (reset per task with the factory settings).

    Raises RuntimeError when the requested GPU backend has no device in this process.
    """
    scene = bpy.context.scene
    if device == "cpu":
        scene.cycles.device = "CPU"
        return
    prefs = bpy.context.preferences.addons["cycles"].preferences
    prefs.compute_device_type = device.upper()
    prefs.refresh_devices()
    gpus = [d for d in prefs.devices if d.type == device.upper()]
    if not gpus:
        raise RuntimeError(f"render.cycles.device = {device!r}: no {device.upper()} device found")
    for d in prefs.devices:
        d.use = d.type == device.upper()
    scene.cycles.device = "GPU"


def gone_at(scene: Scene, g: int) -> dict[int, set[int]]:
    """Id of each object invisible at frame g -> ids of its children (``parent``) visible at g."""
    out = {o.instance_id: set() for o in scene.objects if not o.visible_at(g)}
    by_name = {o.name: o.instance_id for o in scene.objects}
    for o in scene.objects:
        if o.parent in by_name and by_name[o.parent] in out and o.visible_at(g):
            out[by_name[o.parent]].add(o.instance_id)
    return out


class CyclesRenderer:
    """Photoreal RGB plus pass-derived ground truth (see module docstring)."""

    name = "cycles"

    def __init__(self, settings: CyclesSettings | None = None, boundary_depth_jump: float = 0.05):
        self.settings = settings or CyclesSettings()
        self.boundary_depth_jump = float(boundary_depth_jump)
        self._photos = None

    # ------------------------------------------------------------------ scene building

    def build(self, bpy, scene: Scene, camera: int) -> dict:
        """Reset Blender and build ``scene`` seen by camera ``camera``, with render settings applied."""
        s = self.settings
        process.reset(bpy)
        bscene = bpy.context.scene
        bscene.render.engine = "CYCLES"
        mat_rng = scene_rng(scene.seed, scene.index, STREAM_MATERIALS)
        weather_rng = scene_rng(scene.seed, scene.index, STREAM_WEATHER)
        m = s.materials
        photos = []
        if m.photo > 0:
            if self._photos is None:
                self._photos = materials.photo_pool(m.photo_folder)
            photos = self._photos
        night = s.lighting.preset == "night"
        lamps = lighting.street_light_ids(scene) if night else set()
        street_lamps, photo_cache = [], {}

        def material_of(obj):
            mat = materials.make_material(bpy, obj, m, mat_rng, photos)
            if obj.material.texture is None:
                city_looks.apply(bpy, mat, obj, scene.class_names[obj.semantic_class], mat_rng, night, photo_cache)
            if obj.instance_id in lamps:
                street_lamps.extend(lighting.make_lamp(bpy, mat, obj))
            if s.lighting.weather == "rain":
                lighting.make_wet(mat)
            materials.write_normal_aov(mat)
            return mat

        built = build.build_scene(bpy, scene, camera, material_of)
        lights = lighting.add_lights(bpy, scene, s.lighting)
        lights["street_lamps"] = street_lamps
        sun = lights["suns"][0][1:] if lights["suns"] else None
        lighting.setup_world(bpy, scene, s.lighting, sun)
        built["weather"] = lighting.add_rain(bpy, scene, camera, s.lighting, weather_rng) + lighting.add_fog(
            bpy, scene, camera, s.lighting
        )
        built["lights"] = lights
        self._quality(bpy, scene)
        return built

    def _quality(self, bpy, scene: Scene) -> None:
        s = self.settings
        b = bpy.context.scene
        c = b.cycles
        # Cycles probes its GPU libraries when a device or denoiser is first chosen and prints
        # "CUEW initialization failed" on machines without CUDA: noise, since select_device
        # raises its own error when a requested GPU is missing.
        with process.quiet():
            select_device(bpy, s.device)
            c.use_denoising = s.denoiser != "none"
            if s.denoiser != "none":
                c.denoiser = s.denoiser.upper()
        c.samples = s.samples
        c.use_adaptive_sampling = s.adaptive_threshold > 0
        if s.adaptive_threshold > 0:
            c.adaptive_threshold = s.adaptive_threshold
        c.use_fast_gi = s.fast_gi
        c.max_bounces = s.max_bounces
        c.pixel_filter_type = "BLACKMAN_HARRIS"  # not BOX: Cycles' box ignores filter_width (see above)
        c.filter_width = s.filter_width
        c.seed = process.seed_for(scene.seed, scene.index, s.seed)
        c.use_animated_seed = True  # frame-dependent noise, still a pure function of the seed
        r = b.render
        r.resolution_percentage = 100
        r.use_persistent_data = s.persistent_data
        r.threads_mode = "AUTO" if s.threads == 0 else "FIXED"
        if s.threads:
            r.threads = s.threads
        r.use_motion_blur = s.motion_blur > 0
        r.motion_blur_shutter = max(s.motion_blur, 1e-3)
        r.film_transparent = False

    def _needs_gt_render(self, scene: Scene, camera: int) -> bool:
        s = self.settings
        return (
            s.filter_width > GT_FILTER_WIDTH * 1.0001
            or s.motion_blur > 0
            or scene.cameras[camera].fstop is not None
            or s.lighting.hides_from_ground_truth
        )

    @staticmethod
    def _enable_passes(bpy, gt: set[str], high_ids: bool) -> None:
        """Switch on the passes the GT modalities ``gt`` need (Combined, the RGB, is always rendered)."""
        vl = bpy.context.scene.view_layers[0]
        vl.use_pass_combined = True
        vl.use_pass_z = bool(gt & {"depth", "boundary", "flow_fw", "flow_bw", "normals"})
        if "normals" in gt and passes.NORMAL_AOV not in vl.aovs:
            vl.aovs.add().name = passes.NORMAL_AOV  # a COLOR AOV: the materials write the normal there
        vl.use_pass_vector = bool(gt & {"flow_fw", "flow_bw"})
        vl.use_pass_object_index = bool(gt & {"instance", "semantic", "boundary", "flow_fw", "flow_bw"})
        vl.use_pass_material_index = vl.use_pass_object_index and high_ids

    def _gt_mode(self, bpy, built: dict) -> None:
        """Switch the built scene to a clean one-sample GT render (no optics, weather or blur)."""
        b = bpy.context.scene
        b.cycles.samples = 1
        b.cycles.use_adaptive_sampling = False
        b.cycles.use_denoising = False
        b.cycles.filter_width = GT_FILTER_WIDTH
        b.render.use_motion_blur = False
        b.camera.data.dof.use_dof = False
        for obj in built["weather"]:
            obj.hide_render = True

    # ------------------------------------------------------------------ rendering

    def render(self, scene: Scene, camera: int, modalities) -> list[dict[str, np.ndarray]]:
        """One dict per frame with exactly the requested modalities (plus flow validity masks)."""
        modalities = frozenset(modalities)
        unknown = modalities - set(MODALITIES)
        if unknown:
            raise ValueError(f"unknown modalities {sorted(unknown)}; known: {MODALITIES}")
        if not modalities:
            return [{} for _ in range(scene.frames)]
        layers = process.blender(self._render_layers, scene, camera, modalities)
        return self.convert(scene, camera, modalities, layers)

    def _render_layers(self, bpy, scene: Scene, camera: int, modalities: frozenset[str]) -> list[dict]:
        """Build ``scene`` and render it (on the Blender thread): every frame's passes, read into arrays."""
        built = self.build(bpy, scene, camera)
        gt = modalities - {"rgb"}
        high_ids = max((o.instance_id for o in scene.objects), default=0) >= passes.INDEX_RADIX
        with process.private_folder() as tmp:
            if gt and self._needs_gt_render(scene, camera):
                self._enable_passes(bpy, set(), False)
                rgb_layers = (
                    [
                        passes.read_layers(p)["Combined"]
                        for p in process.render_animation(bpy, tmp / "rgb", scene.frames)
                    ]
                    if "rgb" in modalities
                    else None
                )
                self._gt_mode(bpy, built)
                self._enable_passes(bpy, gt, high_ids)
                layers = [passes.read_layers(p) for p in process.render_animation(bpy, tmp / "gt", scene.frames)]
                if rgb_layers is not None:
                    for layer, rgb in zip(layers, rgb_layers):
                        layer["Combined"] = rgb
            else:
                self._enable_passes(bpy, gt, high_ids)
                layers = [passes.read_layers(p) for p in process.render_animation(bpy, tmp, scene.frames)]
        return layers

    def convert(self, scene: Scene, camera: int, modalities: frozenset[str], layers: list[dict]) -> list[dict]:
        """Blender passes of every frame -> our per-frame modality dicts."""
        cam = scene.cameras[camera]
        H, W = cam.height, cam.width
        sem_of = np.zeros(max((o.instance_id for o in scene.objects), default=0) + 1, dtype=np.uint32)
        for o in scene.objects:
            sem_of[o.instance_id] = o.semantic_class
        depths, ids = [], []
        for layer in layers:
            depths.append(passes.depth(layer["Depth"]) if "Depth" in layer else None)
            if "Object Index" in layer:
                i = passes.instance_ids(layer["Object Index"], layer.get("Material Index"))
                i[i >= len(sem_of)] = 0  # weather geometry carries no id
                ids.append(i)
            else:
                ids.append(None)
        poses = [
            np.stack([o.poses[f] for o in scene.objects]) if scene.objects else np.zeros((0, 4, 4))
            for f in range(scene.frames)
        ]
        out = []
        for f, layer in enumerate(layers):
            result: dict[str, np.ndarray] = {}
            if "rgb" in modalities:
                result["rgb"] = np.ascontiguousarray(layer["Combined"][..., :3], dtype=np.float32)
            if "depth" in modalities:
                result["depth"] = depths[f]
            if "instance" in modalities:
                result["instance"] = ids[f]
            if "semantic" in modalities:
                result["semantic"] = sem_of[ids[f]]
            if "boundary" in modalities:
                result["boundary"] = occlusion_boundary(ids[f], depths[f], self.boundary_depth_jump)
            if "normals" in modalities:
                _, rays, _ = unproject(cam.model, cam.intrinsics(f), pixel_centres(W, H), cam.max_angle)
                hit = np.isfinite(depths[f])
                result["normals"] = passes.camera_normals(layer[passes.NORMAL_AOV], cam.poses[f], rays, hit)
            if {"flow_fw", "flow_bw"} & modalities:
                fw, bw = passes.flows(layer["Vector"])
                for key, flow, g in (("flow_fw", fw, f + 1), ("flow_bw", bw, f - 1)):
                    if key not in modalities:
                        continue
                    if 0 <= g < scene.frames:
                        motion = motion_transforms(poses[f], poses[g])
                        motions = {o.instance_id: motion[k] for k, o in enumerate(scene.objects)}
                        vector = None if cam.model == "orthographic" else flow  # see passes docstring
                        flow, valid = passes.flow_valid(
                            vector,
                            depths[f],
                            ids[f],
                            depths[g],
                            ids[g],
                            motions,
                            cam.poses[f],
                            cam.poses[g],
                            cam.model,
                            cam.intrinsics(f),
                            cam.intrinsics(g),
                            cam.max_angle,
                            gone_at(scene, g),
                        )
                    else:
                        valid = np.zeros((H, W), dtype=bool)
                    result[key] = np.where(valid[..., None], flow, 0.0).astype(np.float32)
                    result[key + "_valid"] = valid
            out.append(result)
        return out
