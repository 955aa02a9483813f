"""Lights, world and climate: the scene's suns and point lights, presets, weather and sky.

Presets (``midday``, ``sunset``, ``night``) replace the elevation, power and colour temperature of
the scene's sun (its azimuth is kept); ``night`` also lights the scene's point lights and makes
objects whose semantic class is a street light emissive. Weather: ``cloudy`` dims and softens the
sun under a grey sky, ``fog`` fills the world with a homogeneous scattering volume, ``rain`` adds
thin falling streaks in front of the camera. The world is the scene's background colour, Blender's
sky texture, or a user HDRI. Sun keyframes animate elevation, azimuth, power and temperature.
Nothing here affects the ground-truth passes: weather geometry and the world volume are hidden
in the GT render (see :mod:`worldgen.renderers.cycles`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from worldgen.scene import Light, Scene

from .build import constant_interpolation


@dataclass(frozen=True)
class Preset:
    elevation: float  # degrees (night: the moon)
    power: float  # W/m^2
    temperature: float  # kelvin
    background: tuple[float, float, float]  # world colour when sky = "color"
    sky_strength: float  # strength of Blender's sky texture when sky = "sky_texture"


PRESETS = {
    "midday": Preset(65.0, 3.0, 5800.0, (0.35, 0.5, 0.8), 1.0),
    "sunset": Preset(4.0, 3.0, 2600.0, (0.5, 0.28, 0.15), 2.0),
    "night": Preset(35.0, 0.03, 7500.0, (0.004, 0.005, 0.01), 0.01),
}
SKY_TEXTURE_STRENGTH = 1.0  # Hosek-Wilkie sky, next to a sun of a few W/m^2
STREET_LIGHT_CLASSES = ("street_light", "streetlight", "street_lamp", "lamp_post", "lamp")
OVERCAST = ("cloudy", "fog", "rain")  # weathers under a grey, even sky
LAMP_POWER = 1000.0  # W, the spot under each street-light head at night
RAIN_SPEED = 7.0  # m/s, terminal velocity of a 2 mm drop
RAIN_SHUTTER = 1 / 60  # s: a streak is the drop's fall over one exposure


@dataclass(frozen=True)
class SunKey:
    frame: int
    elevation: float | None = None  # degrees
    azimuth: float | None = None  # degrees, counter-clockwise from +x
    power: float | None = None
    temperature: float | None = None  # kelvin


@dataclass(frozen=True)
class LightingOptions:
    preset: str = "scene"  # scene | midday | sunset | night
    weather: str = "clear"  # clear | cloudy | fog | rain
    sky: str = "color"  # color | sky_texture | hdri
    hdri: str | None = None
    hdri_strength: float = 1.0
    fog_density: float | None = None  # 1/m, extinction of the fog; None: FOG_OPTICAL_DEPTH / scene_scale
    rain_drops: int = 300
    sun_keyframes: tuple[SunKey, ...] = ()

    @property
    def hides_from_ground_truth(self) -> bool:
        """Weather that puts matter between camera and surfaces needs a separate, clear GT render."""
        return self.weather in ("fog", "rain")


def _sun_angles(light: Light) -> tuple[float, float]:
    d = -np.asarray(light.direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    return math.degrees(math.asin(np.clip(d[2], -1, 1))), math.degrees(math.atan2(d[1], d[0]))


def _sun_rotation(elevation: float, azimuth: float):
    """Euler XYZ of a Blender sun (it shines along its local −z) for a sun at elevation/azimuth (deg)."""
    from scipy.spatial.transform import Rotation

    el, az = math.radians(elevation), math.radians(azimuth)
    to_sun = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    z = to_sun  # local +z points at the sun, so −z is the direction light travels
    x = np.cross([0.0, 0.0, 1.0], z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    return Rotation.from_matrix(np.stack([x, y, z], axis=1)).as_euler("xyz")


def add_lights(bpy, scene: Scene, options: LightingOptions) -> dict:
    """Blender lights for the scene's lights under the preset; returns them by role."""
    col = bpy.context.scene.collection
    suns, points = [], []
    preset = PRESETS.get(options.preset)
    for k, light in enumerate(scene.lights):
        if light.kind == "sun":
            data = bpy.data.lights.new(f"sun{k}", "SUN")
            data.energy = light.power
            data.color = light.color
            data.angle = math.radians(0.53)
            el, az = _sun_angles(light)
            if preset is not None:
                el, data.energy = preset.elevation, preset.power
                data.use_temperature, data.temperature = True, preset.temperature
            if options.weather in ("cloudy", "rain"):
                data.energy *= 0.15
                data.angle = math.radians(35.0)
            obj = bpy.data.objects.new(f"sun{k}", data)
            obj.rotation_euler = _sun_rotation(el, az)
            col.objects.link(obj)
            suns.append((obj, el, az))
            _sun_keys(obj, data, el, az, options)
        elif light.kind == "point":
            data = bpy.data.lights.new(f"lamp{k}", "POINT")
            data.energy = light.power * (1.0 if options.preset != "night" else 5.0)
            data.color = light.color
            obj = bpy.data.objects.new(f"lamp{k}", data)
            obj.location = light.position
            col.objects.link(obj)
            points.append(obj)
        else:
            raise ValueError(f"light {k}: unknown kind {light.kind!r} (sun or point)")
    return {"suns": suns, "points": points}


def _sun_keys(obj, data, el: float, az: float, options: LightingOptions) -> None:
    for key in options.sun_keyframes:
        e = key.elevation if key.elevation is not None else el
        a = key.azimuth if key.azimuth is not None else az
        obj.rotation_euler = _sun_rotation(e, a)
        obj.keyframe_insert("rotation_euler", frame=key.frame)
        if key.power is not None:
            data.energy = key.power
            data.keyframe_insert("energy", frame=key.frame)
        if key.temperature is not None:
            data.use_temperature = True
            data.temperature = key.temperature
            data.keyframe_insert("temperature", frame=key.frame)


def street_light_ids(scene: Scene) -> set[int]:
    """Instance ids of the objects whose semantic class names a street light."""
    classes = {i for i, n in enumerate(scene.class_names) if n.lower() in STREET_LIGHT_CLASSES}
    return {o.instance_id for o in scene.objects if o.semantic_class in classes}


def lamp_head(obj) -> tuple[np.ndarray, float] | None:
    """Where a street light's lamp is, in the object's frame: (centre of its glass, height of the glass).

    The glass is the lowest downward-facing surface in the top 5 % of the mesh (the bottom of
    the head, not the arm above it); None if the mesh has no downward face up there.
    """
    mesh = obj.mesh
    z = np.asarray(mesh.triangles_center)[:, 2]
    top = float(mesh.bounds[1][2])
    height = top - float(mesh.bounds[0][2])
    down = (np.asarray(mesh.face_normals)[:, 2] < -0.9) & (z > top - 0.05 * height)
    if not down.any():
        return None
    glass = down & (z < z[down].min() + 0.02)
    return np.asarray(mesh.triangles_center)[glass].mean(axis=0), float(z[glass].mean())


def make_lamp(bpy, material, obj, strength: float = 40.0, colour=(1.0, 0.75, 0.45)) -> list:
    """Night street light: its glass glows (only the glass: the pole stays a pole) and a spot under it
    lights the street. Returns the Blender lights added."""
    head = lamp_head(obj)
    if head is None:
        return []
    centre, z = head
    tree = material.node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = nodes.get("Principled BSDF")
    coord, geometry = nodes.new("ShaderNodeTexCoord"), nodes.new("ShaderNodeNewGeometry")
    sep_p, sep_n = nodes.new("ShaderNodeSeparateXYZ"), nodes.new("ShaderNodeSeparateXYZ")
    links.new(coord.outputs["Object"], sep_p.inputs[0])
    links.new(geometry.outputs["Normal"], sep_n.inputs[0])
    near = nodes.new("ShaderNodeMath")
    near.operation = "COMPARE"
    links.new(sep_p.outputs[2], near.inputs[0])
    near.inputs[1].default_value, near.inputs[2].default_value = z, 0.02
    facing = nodes.new("ShaderNodeMath")
    facing.operation = "LESS_THAN"
    links.new(sep_n.outputs[2], facing.inputs[0])
    facing.inputs[1].default_value = -0.5
    glow = nodes.new("ShaderNodeMath")
    glow.operation = "MULTIPLY"
    links.new(near.outputs[0], glow.inputs[0])
    links.new(facing.outputs[0], glow.inputs[1])
    power = nodes.new("ShaderNodeMath")
    power.operation = "MULTIPLY"
    links.new(glow.outputs[0], power.inputs[0])
    power.inputs[1].default_value = strength
    bsdf.inputs["Emission Color"].default_value = (*colour, 1.0)
    links.new(power.outputs[0], bsdf.inputs["Emission Strength"])
    data = bpy.data.lights.new(f"{obj.name}.lamp", "SPOT")
    data.energy, data.color = LAMP_POWER, colour
    data.spot_size, data.spot_blend = math.radians(130.0), 0.4
    data.shadow_soft_size = 0.15
    lamp = bpy.data.objects.new(f"{obj.name}.lamp", data)  # a spot shines along its local -z: down
    bpy.context.scene.collection.objects.link(lamp)
    pose = obj.poses[0]
    lamp.location = pose[:3, :3] @ (centre - [0.0, 0.0, 0.03]) + pose[:3, 3]  # just under the glass
    return [lamp]


def make_wet(material) -> None:
    """Rain: surfaces darken (water fills the pores) and gain a glossy water film."""
    tree = material.node_tree
    bsdf = tree.nodes.get("Principled BSDF")
    colour = bsdf.inputs["Base Color"]
    darken = tree.nodes.new("ShaderNodeMix")
    darken.data_type = "RGBA"
    darken.blend_type = "MULTIPLY"
    darken.inputs["Factor"].default_value = 1.0
    darken.inputs["B"].default_value = (0.55, 0.55, 0.58, 1.0)
    if colour.links:
        tree.links.new(colour.links[0].from_socket, darken.inputs["A"])
    else:
        darken.inputs["A"].default_value = colour.default_value
    tree.links.new(darken.outputs["Result"], colour)
    bsdf.inputs["Coat Weight"].default_value = 0.8
    bsdf.inputs["Coat Roughness"].default_value = 0.05


def setup_world(bpy, scene: Scene, options: LightingOptions, sun_angles: tuple[float, float] | None):
    """The world shader (background colour, sky texture or HDRI) and, for fog, its volume."""
    world = bpy.data.worlds.new("world")
    bpy.context.scene.world = world
    nodes, links = world.node_tree.nodes, world.node_tree.links
    background = nodes.get("Background") or nodes.new("ShaderNodeBackground")
    output = nodes.get("World Output") or nodes.new("ShaderNodeOutputWorld")
    links.new(background.outputs["Background"], output.inputs["Surface"])
    preset = PRESETS.get(options.preset)
    strength = 1.0
    if options.sky == "hdri":
        if options.hdri is None or not Path(options.hdri).is_file():
            raise FileNotFoundError(f"render.cycles.lighting.hdri: no such file: {options.hdri}")
        env = nodes.new("ShaderNodeTexEnvironment")
        env.image = bpy.data.images.load(options.hdri, check_existing=True)
        links.new(env.outputs["Color"], background.inputs["Color"])
        strength = options.hdri_strength
    elif options.sky == "sky_texture":
        sky = nodes.new("ShaderNodeTexSky")
        # Hosek-Wilkie: analytic and cheap. Blender's physical MULTIPLE_SCATTERING sky recomputes a
        # table at every frame's sync (~0.6 s per frame on 2 CPU cores), more than the render itself.
        sky.sky_type = "HOSEK_WILKIE"
        el, az = sun_angles if sun_angles is not None else (45.0, 0.0)
        if preset is not None:
            el = preset.elevation if options.preset != "night" else -10.0  # the moon lights a dark sky
        e, a = math.radians(max(el, 0.5)), math.radians(az)
        sky.sun_direction = (math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e))
        sky.turbidity = 2.5 if options.preset != "sunset" else 4.0
        sky.ground_albedo = 0.3
        links.new(sky.outputs["Color"], background.inputs["Color"])
        strength = preset.sky_strength if preset is not None else SKY_TEXTURE_STRENGTH
    else:
        colour = preset.background if preset is not None else scene.background_color
        background.inputs["Color"].default_value = (*colour, 1.0)
    if options.weather in OVERCAST and options.sky != "hdri":  # overcast: a grey, even sky
        grey = 0.35 * (preset.power / 3.0 if preset is not None else 1.0)
        background.inputs["Color"].default_value = (grey, grey, grey * 1.05, 1.0)
        for link in list(background.inputs["Color"].links):
            links.remove(link)
        strength = 1.0
    background.inputs["Strength"].default_value = strength
    # Importance map of the world for light sampling, evaluated at every frame's sync: Blender's
    # default 1024 costs more than a small render; 256 samples a sky well (the sun lamp carries the
    # direct light).
    world.cycles.sampling_method = "MANUAL"
    world.cycles.sample_map_resolution = 256 if options.sky != "color" else 64
    return world


FOG_OPTICAL_DEPTH = 1.0  # default fog: the scene's median object is seen through exp(-1) = 37 % transmittance


def scene_scale(scene: Scene, camera_index: int) -> float:
    """Median distance (m) from the camera at frame 0 to the centres of the objects in front of it.

    The length that makes a weather preset look alike on a 1 m pile and a 600 m city.
    """
    cam = scene.cameras[camera_index].poses[0]
    to_cam = np.linalg.inv(cam)
    dists = []
    for o in scene.objects:
        if not len(o.mesh.vertices):
            continue
        c = o.poses[0] @ np.append(np.asarray(o.mesh.bounds, dtype=np.float64).mean(axis=0), 1.0)
        if (to_cam @ c)[2] > 0:
            dists.append(float(np.linalg.norm(c[:3] - cam[:3, 3])))
    return float(np.median(dists)) if dists else 10.0


def fog_sigma(scene: Scene, camera_index: int, options: LightingOptions) -> float:
    """Extinction coefficient of the fog (1/m): the spec's ``fog_density``, else scaled to the scene."""
    if options.fog_density is not None:
        return float(options.fog_density)
    return FOG_OPTICAL_DEPTH / scene_scale(scene, camera_index)


def scene_bounds(scene: Scene, camera_index: int) -> tuple[np.ndarray, np.ndarray]:
    """World-space (lo, hi) corners around every object (frame 0) and the camera's whole path."""
    points = [scene.cameras[camera_index].poses[:, :3, 3]]
    for o in scene.objects:
        if len(o.mesh.vertices):
            lo, hi = np.asarray(o.mesh.bounds, dtype=np.float64)
            corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            points.append((corners @ o.poses[0].T)[:, :3])
    points = np.concatenate(points)
    return points.min(axis=0), points.max(axis=0)


def add_fog(bpy, scene: Scene, camera_index: int, options: LightingOptions) -> list:
    """A homogeneous scattering volume around camera and scene, extinction ``fog_sigma`` per metre.

    A box, not a world volume (that would swallow the sun): it spans the scene and the camera's
    path with a margin of a tenth of the scene's scale, so sunlight crosses only the scene's own
    height of fog. Volume Scatter with a white colour has extinction = scattering = its density,
    so the transmittance to a surface at distance d is exactly exp(-sigma d) (tests/test_pictures.py).
    """
    if options.weather != "fog":
        return []
    sigma = fog_sigma(scene, camera_index, options)
    lo, hi = scene_bounds(scene, camera_index)
    pad = 0.1 * scene_scale(scene, camera_index) + 0.05
    lo, hi = lo - pad, hi + pad
    mesh = bpy.data.meshes.new("fog")
    v = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    mesh.from_pydata(v, [], [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)])
    mat = bpy.data.materials.new("fog")
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.remove(nodes.get("Principled BSDF"))
    vol = nodes.new("ShaderNodeVolumeScatter")
    vol.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    vol.inputs["Density"].default_value = sigma
    vol.inputs["Anisotropy"].default_value = 0.3  # water droplets scatter forwards
    links.new(vol.outputs["Volume"], nodes.get("Material Output").inputs["Volume"])
    mesh.materials.append(mat)
    obj = bpy.data.objects.new("fog", mesh)
    obj["worldgen_fog_sigma"] = sigma  # recorded on the object: tests read it back
    bpy.context.scene.collection.objects.link(obj)
    return [obj]


def add_rain(bpy, scene: Scene, camera_index: int, options: LightingOptions, rng: np.random.Generator) -> list:
    """Rain: thin, translucent, motion-blurred streaks in the camera's near field (hidden from ground truth).

    Each drop is a ribbon 2 mm wide and as long as its fall over one exposure (RAIN_SPEED x
    RAIN_SHUTTER ~ 12 cm), seen at 0.4 to 8 m: beyond that drops are far below a pixel. The
    drops ride with the camera (their positions are keyed per frame in its frame) and fall at
    RAIN_SPEED, wrapping round a box 4 m high, so every frame of a moving camera has rain. The
    material is mostly transparent with a faint refraction, the way streaks look on film.
    """
    if options.weather != "rain":
        return []
    cam = scene.cameras[camera_index]
    mat = bpy.data.materials.new("rain")
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    out = nodes.get("Material Output")
    nodes.remove(nodes.get("Principled BSDF"))
    glass, clear, mix = (
        nodes.new("ShaderNodeBsdfGlass"),
        nodes.new("ShaderNodeBsdfTransparent"),
        nodes.new("ShaderNodeMixShader"),
    )
    glass.inputs["IOR"].default_value = 1.33
    glass.inputs["Roughness"].default_value = 0.1
    mix.inputs["Fac"].default_value = 0.4  # 40 % of the light that meets a streak is refracted
    links.new(clear.outputs[0], mix.inputs[1])
    links.new(glass.outputs[0], mix.inputs[2])
    links.new(mix.outputs[0], out.inputs["Surface"])
    w, h = 0.001, RAIN_SPEED * RAIN_SHUTTER / 2
    mesh = bpy.data.meshes.new("raindrop")
    v = [(-w, 0, -h), (w, 0, -h), (w, 0, h), (-w, 0, h), (0, -w, -h), (0, w, -h), (0, w, h), (0, -w, h)]
    mesh.from_pydata(v, [], [(0, 1, 2, 3), (4, 5, 6, 7)])
    mesh.materials.append(mat)
    col = bpy.context.scene.collection
    fall = RAIN_SPEED / scene.fps  # metres per frame
    tan_x = cam.width / 2 / cam.K[0, 0]
    drops = []
    for k in range(options.rain_drops):
        depth = 0.4 * (8.0 / 0.4) ** rng.uniform()  # log-uniform: as many drops near as far, per pixel area
        local = np.array([rng.uniform(-1.2, 1.2) * tan_x * depth, 0.0, depth])  # OpenCV camera frame
        height = rng.uniform(-2.0, 2.0)  # world metres about the camera's line of sight
        obj = bpy.data.objects.new(f"rain{k}", mesh)
        col.objects.link(obj)
        obj.rotation_euler = (0.0, 0.0, float(rng.uniform(0, math.pi)))
        for f in range(scene.frames):
            p = cam.poses[f][:3, :3] @ local + cam.poses[f][:3, 3]
            obj.location = (p[0], p[1], p[2] + (height - fall * f + 2.0) % 4.0 - 2.0)
            obj.keyframe_insert("location", frame=f)
        constant_interpolation(obj)  # the streak is the blur: no smear across a wrap
        drops.append(obj)
    return drops
