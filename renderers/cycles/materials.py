"""Materials: a principled BSDF per object, with the scene's texture image when it has one.

Variations (see :class:`MaterialOptions`) are drawn from an explicit ``numpy.random.Generator``:
procedural textures, photos warped onto objects, and *variational texture mapping* (thesis
§4.2.2): displacement and normal-map strengths drawn from the spec and the maps perturbed with
additive white Gaussian noise, so one mesh renders as structurally different variants.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from worldgen.scene import SceneObject

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".bmp", ".webp")
PHOTO_SIZE = 256  # bundled photos are downsampled once to this longest side


@dataclass(frozen=True)
class MaterialOptions:
    """How the renderer varies each object's look (plain data, from ``render.cycles.materials``)."""

    procedural: float = 0.0  # probability that an untextured object gets a procedural texture
    photo: float = 0.0  # probability that an untextured object gets a photo warped onto it
    photo_folder: str | None = None  # user images; None: scikit-image's bundled photos
    displacement: tuple[float, float] = (0.0, 0.0)  # range of displacement strength, metres
    normal_strength: tuple[float, float] = (0.0, 0.0)  # range of normal-map strength
    noise_sigma: float = 0.0  # std of the additive white Gaussian noise on the height map
    map_size: int = 64  # texels of the generated height map


def _principled(nodes):
    bsdf = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    return bsdf


def new_material(bpy, name: str):
    mat = bpy.data.materials.new(name)
    return mat, mat.node_tree.nodes, mat.node_tree.links, _principled(mat.node_tree.nodes)


def load_image(bpy, path: str):
    """A Blender image for ``path``; one clear error if it is not a readable image."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"texture: no such file: {path}")
    try:
        return bpy.data.images.load(str(p), check_existing=True)
    except RuntimeError as e:
        raise ValueError(f"texture: cannot read image {path}: {e}") from None


def image_from_array(bpy, name: str, rgba: np.ndarray):
    """A Blender image (in memory, not packed) from a float (H, W, 4) array in [0, 1], row 0 at the top."""
    h, w = rgba.shape[:2]
    img = bpy.data.images.new(name, width=w, height=h, alpha=True, float_buffer=True)
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1], dtype=np.float32).ravel())  # Blender: bottom row first
    return img


def photo_pool(folder: str | None) -> list:
    """Photos to warp onto objects: image files in ``folder``, or scikit-image's bundled photos (offline)."""
    if folder is not None:
        files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise FileNotFoundError(f"render.cycles.materials.photo_folder: no images in {folder}")
        return [str(p) for p in files]
    from skimage import data  # bundled with the wheel: no download

    names = [
        "astronaut",
        "coffee",
        "chelsea",
        "rocket",
        "brick",
        "grass",
        "gravel",
        "hubble_deep_field",
    ]  # in the wheel
    return [("skimage", n, _photo_array(getattr(data, n)())) for n in names]


def _photo_array(img: np.ndarray, size: int = PHOTO_SIZE) -> np.ndarray:
    """(size', size', 4) linear float RGBA of a photo, longest side ``size`` (textures at dataset scale)."""
    import cv2

    img = np.asarray(img, dtype=np.float32)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3] / (255.0 if img.max() > 1.0 else 1.0)
    scale = size / max(img.shape[:2])
    if scale < 1:
        img = cv2.resize(img, (round(img.shape[1] * scale), round(img.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    img = img**2.2  # sRGB-ish photo -> linear
    return np.concatenate([img, np.ones(img.shape[:2] + (1,), np.float32)], axis=2)


def height_map(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    """A smooth random height field in [0, 1] plus additive white Gaussian noise of std ``sigma``."""
    from scipy.ndimage import gaussian_filter

    base = gaussian_filter(rng.standard_normal((size, size)), sigma=size / 16, mode="wrap")
    base = (base - base.min()) / max(float(np.ptp(base)), 1e-12)
    return base + sigma * rng.standard_normal((size, size))


def make_material(bpy, obj: SceneObject, options: MaterialOptions, rng: np.random.Generator, photos: list):
    """The object's Blender material (one per object: its index pass carries the id's high bits)."""
    m = obj.material
    mat, nodes, links, bsdf = new_material(bpy, f"{obj.name}.{m.name}")
    bsdf.inputs["Base Color"].default_value = (*m.base_color, 1.0)
    bsdf.inputs["Roughness"].default_value = m.roughness
    bsdf.inputs["Metallic"].default_value = m.metallic
    color_socket = bsdf.inputs["Base Color"]
    uv = nodes.new("ShaderNodeTexCoord")
    if m.texture is not None:
        tex = nodes.new("ShaderNodeTexImage")
        tex.image = load_image(bpy, m.texture)
        links.new(uv.outputs["UV"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], color_socket)
    else:
        draw = rng.uniform()
        if draw < options.photo and photos:
            entry = photos[int(rng.integers(len(photos)))]
            tex = nodes.new("ShaderNodeTexImage")
            tex.image = (
                load_image(bpy, entry)
                if isinstance(entry, str)
                else image_from_array(bpy, f"photo.{entry[1]}", entry[2])
            )
            links.new(uv.outputs["UV"], tex.inputs["Vector"])
            links.new(tex.outputs["Color"], color_socket)
        elif draw < options.photo + options.procedural:
            kind = (
                "ShaderNodeTexNoise",
                "ShaderNodeTexVoronoi",
                "ShaderNodeTexChecker",
                "ShaderNodeTexWave",
                "ShaderNodeTexBrick",
            )[int(rng.integers(5))]
            tex = nodes.new(kind)
            tex.inputs["Scale"].default_value = float(rng.uniform(2.0, 12.0))
            ramp = nodes.new("ShaderNodeMix")
            ramp.data_type = "RGBA"
            ramp.inputs["A"].default_value = (*m.base_color, 1.0)
            other = np.clip(np.asarray(m.base_color) * rng.uniform(0.3, 1.6, 3), 0.0, 1.0)
            ramp.inputs["B"].default_value = (*other, 1.0)
            links.new(uv.outputs["Object"], tex.inputs["Vector"])
            factor = tex.outputs["Fac"] if "Fac" in tex.outputs else tex.outputs[0]
            links.new(factor, ramp.inputs["Factor"])
            links.new(ramp.outputs["Result"], color_socket)
    _variational_relief(bpy, mat, nodes, links, bsdf, uv, options, rng, obj.name)
    return mat


def _variational_relief(bpy, mat, nodes, links, bsdf, uv, options: MaterialOptions, rng, name: str) -> None:
    """Thesis §4.2.2: a noisy height map drives bump (normal-map strength) and displacement strength."""
    lo_d, hi_d = options.displacement
    lo_n, hi_n = options.normal_strength
    if hi_d <= 0 and hi_n <= 0:
        return
    strength = float(rng.uniform(lo_n, hi_n)) if hi_n > 0 else 0.0
    distance = float(rng.uniform(lo_d, hi_d)) if hi_d > 0 else 0.0
    h = height_map(rng, options.map_size, options.noise_sigma)
    img = image_from_array(bpy, f"height.{name}", np.repeat(np.clip(h, 0, None)[..., None], 4, axis=2))
    img.colorspace_settings.name = "Non-Color"
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = img
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    bump = nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = min(strength, 1.0)
    bump.inputs["Distance"].default_value = max(distance, 1e-4)
    links.new(tex.outputs["Color"], bump.inputs["Height"])
    links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    mat["worldgen_relief"] = (strength, distance)  # recorded on the material: tests read it back


def write_normal_aov(material) -> None:
    """Route the interpolated geometric normal (no bump) to the ground-truth AOV (passes.NORMAL_AOV)."""
    from .passes import NORMAL_AOV

    nodes, links = material.node_tree.nodes, material.node_tree.links
    geometry = nodes.new("ShaderNodeNewGeometry")
    aov = nodes.new("ShaderNodeOutputAOV")
    aov.aov_name = NORMAL_AOV
    links.new(geometry.outputs["Normal"], aov.inputs["Color"])
