"""Procedural city materials: facades with window grids, tiled roofs, asphalt, paving and kerbs, grass.

Chosen by the object's semantic class name (``building``, ``roof``, ``road``, ...), so any generator
that uses these names gets them. Everything is Blender shader nodes on object coordinates; nothing
needs UVs. Facade coordinates: ``s`` runs along each wall (object position dotted with the wall's
horizontal tangent, normal x up) and ``z`` up it, in metres, so a window grid has one row per
storey (``Material.storey_height``, from ``building:levels``) and bays of a width drawn per
building. Grass, gravel and brick photos are scikit-image's bundled (offline) images, box-projected
with a per-object random offset, rotation and scale: the pile's variational mapping applied to
a city. At night a drawn fraction of windows glows (a white-noise value per window cell).

All randomness comes from the renderer's per-scene material stream (one draw sequence per object,
in scene order), so a scene's look is a pure function of (seed, index).
"""

from __future__ import annotations

import numpy as np

from worldgen.scene import SceneObject

PHOTOS = ("grass", "gravel", "brick")  # scikit-image's bundled grayscale photos (no download)
# Photo-textured surfaces average PHOTO_ALBEDO x their base colour: the generators' colours are
# tuned for the Lambert preview (grass 0.58 green); real grass and gravel have albedos of 0.1-0.3.
PHOTO_ALBEDO = 0.4
LOOKS = ("building", "roof", "road", "sidewalk", "path", "ground", "vegetation", "water", "railway", "tree")


class Nodes:
    """Small helper over a material's node tree: ``n.math("MULTIPLY", a, 2.0)`` wires and returns a socket."""

    def __init__(self, mat):
        self.tree = mat.node_tree
        self.nodes, self.links = mat.node_tree.nodes, mat.node_tree.links
        self.coord = self.nodes.new("ShaderNodeTexCoord")
        self.geometry = self.nodes.new("ShaderNodeNewGeometry")

    def _set(self, socket, value):
        if hasattr(value, "node"):
            self.links.new(value, socket)
        elif value is not None:
            socket.default_value = value

    def math(self, op: str, a, b=None):
        node = self.nodes.new("ShaderNodeMath")
        node.operation = op
        self._set(node.inputs[0], a)
        if b is not None:
            self._set(node.inputs[1], b)
        return node.outputs[0]

    def vmath(self, op: str, a, b=None, output: int = 0):
        node = self.nodes.new("ShaderNodeVectorMath")
        node.operation = op
        self._set(node.inputs[0], a)
        if b is not None:
            self._set(node.inputs[1], b)
        return node.outputs[output]

    def xyz(self, x, y, z=0.0):
        node = self.nodes.new("ShaderNodeCombineXYZ")
        for socket, v in zip(node.inputs, (x, y, z)):
            self._set(socket, v)
        return node.outputs[0]

    def split(self, vector):
        node = self.nodes.new("ShaderNodeSeparateXYZ")
        self._set(node.inputs[0], vector)
        return node.outputs

    def mix(self, factor, a, b):
        node = self.nodes.new("ShaderNodeMix")
        node.data_type = "RGBA"
        self._set(node.inputs["Factor"], factor)
        self._set(node.inputs["A"], a)
        self._set(node.inputs["B"], b)
        return node.outputs["Result"]

    def mixf(self, factor, a, b):
        node = self.nodes.new("ShaderNodeMix")
        node.data_type = "FLOAT"
        self._set(node.inputs["Factor"], factor)
        self._set(node.inputs["A"], a)
        self._set(node.inputs["B"], b)
        return node.outputs["Result"]

    def tex(self, kind: str, vector, **inputs):
        node = self.nodes.new(kind)
        self._set(node.inputs["Vector"], vector)
        for key, value in inputs.items():
            if key in node.inputs:
                self._set(node.inputs[key], value)
            else:
                setattr(node, key, value)
        return node

    def band(self, x, lo: float, hi: float):
        """1 where lo < fract(x) < hi."""
        f = self.math("FRACT", x)
        return self.math("MULTIPLY", self.math("GREATER_THAN", f, lo), self.math("LESS_THAN", f, hi))


def facade_coords(n: Nodes, scale_s: float = 1.0, scale_z: float = 1.0):
    """(s, z) in metres over the object's faces: s along the face's horizontal tangent, z up."""
    tangent = n.vmath("NORMALIZE", n.vmath("CROSS_PRODUCT", n.geometry.outputs["Normal"], (0.0, 0.0, 1.0)))
    p = n.coord.outputs["Object"]
    s = n.vmath("DOT_PRODUCT", p, tangent, output=1)
    z = n.split(p)[2]
    return n.math("MULTIPLY", s, scale_s), n.math("MULTIPLY", z, scale_z)


def photo_image(bpy, name: str, cache: dict):
    """(Blender image, mean linear value) of a bundled grayscale photo, built once per render."""
    if name not in cache:
        from skimage import data

        from .materials import _photo_array, image_from_array

        rgba = _photo_array(getattr(data, name)(), size=512)
        cache[name] = (image_from_array(bpy, f"photo.{name}", rgba), float(rgba[..., :3].mean()))
    return cache[name]


def photo_factor(bpy, n: Nodes, name: str, tile: float, rng: np.random.Generator, cache: dict):
    """The photo as a factor averaging PHOTO_ALBEDO, box-projected in tiles of ``tile`` metres, placed at random."""
    mapping = n.nodes.new("ShaderNodeMapping")
    n.links.new(n.coord.outputs["Object"], mapping.inputs["Vector"])
    mapping.inputs["Location"].default_value = tuple(rng.uniform(0, tile, 3))
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, float(rng.uniform(0, 2 * np.pi)))
    k = 1.0 / (tile * float(rng.uniform(0.8, 1.25)))
    mapping.inputs["Scale"].default_value = (k, k, k)
    image, mean = photo_image(bpy, name, cache)
    tex = n.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.projection = "BOX"
    tex.projection_blend = 0.3
    n.links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    return n.math("MULTIPLY", tex.outputs["Color"], PHOTO_ALBEDO / max(mean, 1e-3))


def _tint(n: Nodes, colour, factor):
    """Base colour x factor (a texture's luminance around 1)."""
    node = n.nodes.new("ShaderNodeMix")
    node.data_type = "RGBA"
    node.blend_type = "MULTIPLY"
    node.inputs["Factor"].default_value = 1.0
    node.inputs["A"].default_value = (*colour, 1.0)
    n._set(node.inputs["B"], factor)
    return node.outputs["Result"]


def _grain(n: Nodes, scale: float, amount: float, detail: float = 6.0):
    """1 +/- amount of fractal noise at ``scale`` per metre."""
    noise = n.tex("ShaderNodeTexNoise", n.coord.outputs["Object"], Scale=scale, Detail=detail)
    return n.math("ADD", n.math("MULTIPLY", n.math("SUBTRACT", noise.outputs["Fac"], 0.5), 2 * amount), 1.0)


def _bump(n: Nodes, bsdf, height, strength: float, distance: float):
    bump = n.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = strength
    bump.inputs["Distance"].default_value = distance
    n._set(bump.inputs["Height"], height)
    n.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])


def apply(bpy, mat, obj: SceneObject, class_name: str, rng: np.random.Generator, night: bool, cache: dict) -> bool:
    """Give ``mat`` (a principled material) the city look of its class; False if the class has none."""
    if class_name not in LOOKS:
        return False
    n = Nodes(mat)
    bsdf = n.nodes.get("Principled BSDF")
    colour = tuple(obj.material.base_color)
    col_in, rough_in = bsdf.inputs["Base Color"], bsdf.inputs["Roughness"]
    if class_name == "building":
        _facade(bpy, n, bsdf, colour, obj.material.storey_height or 3.0, rng, night, cache)
    elif class_name == "roof":
        flat = _is_flat(obj)
        if flat:  # bitumen and gravel
            n._set(col_in, _tint(n, colour, photo_factor(bpy, n, "gravel", 1.5, rng, cache)))
            rough_in.default_value = 0.95
        else:  # rows of tiles along the eaves
            s, z = facade_coords(n, 1.0, 1.0)
            tiles = n.tex(
                "ShaderNodeTexBrick",
                n.xyz(s, z),
                Scale=1.0,
                **{"Mortar Size": 0.015, "Bias": 0.0, "Brick Width": 0.3, "Row Height": 0.18},
            )
            n.links.new(tiles.outputs["Color"], col_in)
            tiles.inputs["Color1"].default_value = (*colour, 1.0)
            tiles.inputs["Color2"].default_value = (*(np.asarray(colour) * 0.75), 1.0)
            tiles.inputs["Mortar"].default_value = (*(np.asarray(colour) * 0.4), 1.0)
            _bump(n, bsdf, tiles.outputs["Fac"], 0.4, 0.01)
            rough_in.default_value = 0.6
    elif class_name in ("road", "railway"):
        grain = n.math("MULTIPLY", _grain(n, 3.0, 0.12), _grain(n, 60.0, 0.25, 2.0))
        n._set(col_in, _tint(n, colour, grain))
        rough_in.default_value = 0.85
        _bump(n, bsdf, _grain(n, 60.0, 0.5, 2.0), 0.3, 0.005)
    elif class_name in ("sidewalk", "path"):
        top = n.math("GREATER_THAN", n.split(n.geometry.outputs["Normal"])[2], 0.5)
        if class_name == "sidewalk":  # square paving slabs on top, light granite kerb stones on the sides
            p = n.split(n.coord.outputs["Object"])
            slabs = n.tex(
                "ShaderNodeTexBrick",
                n.xyz(p[0], p[1]),
                Scale=1.0,
                **{"Mortar Size": 0.01, "Brick Width": 0.6, "Row Height": 0.6, "offset": 0.0},
            )
            slabs.inputs["Color1"].default_value = (*colour, 1.0)
            slabs.inputs["Color2"].default_value = (*(np.asarray(colour) * 0.9), 1.0)
            slabs.inputs["Mortar"].default_value = (*(np.asarray(colour) * 0.6), 1.0)
            kerb = (*np.clip(np.asarray(colour) * 1.25, 0, 1), 1.0)
            n._set(col_in, n.mix(top, kerb, _tint(n, (1.0, 1.0, 1.0), slabs.outputs["Color"])))
            _bump(n, bsdf, slabs.outputs["Fac"], 0.3, 0.005)
        else:
            n._set(col_in, _tint(n, colour, photo_factor(bpy, n, "gravel", 1.0, rng, cache)))
        rough_in.default_value = 0.8
    elif class_name in ("vegetation", "ground"):
        photo = photo_factor(bpy, n, "grass" if class_name == "vegetation" else "gravel", 2.0, rng, cache)
        n._set(col_in, _tint(n, colour, n.math("MULTIPLY", photo, _grain(n, 0.15, 0.2, 3.0))))
        _bump(n, bsdf, photo, 0.3, 0.02)
        rough_in.default_value = 0.9
    elif class_name == "water":
        waves = n.tex("ShaderNodeTexNoise", n.coord.outputs["Object"], Scale=0.8, Detail=4.0)
        _bump(n, bsdf, waves.outputs["Fac"], 0.15, 0.05)
        rough_in.default_value = 0.05
    elif class_name == "tree":  # leafy crowns: clumps of colour and relief
        leaves = n.tex("ShaderNodeTexVoronoi", n.coord.outputs["Object"], Scale=4.0)
        n._set(col_in, _tint(n, colour, n.math("ADD", n.math("MULTIPLY", leaves.outputs["Distance"], 0.8), 0.6)))
        _bump(n, bsdf, leaves.outputs["Distance"], 0.8, 0.05)
        rough_in.default_value = 0.7
    mat["worldgen_look"] = class_name  # recorded on the material: tests read it back
    return True


def _is_flat(obj: SceneObject) -> bool:
    """No sloped face: a flat roof slab (horizontal deck, vertical edges)."""
    nz = np.abs(np.asarray(obj.mesh.face_normals)[:, 2])
    return not bool(np.any((nz > 0.05) & (nz < 0.999)))


def _facade(bpy, n: Nodes, bsdf, colour, storey: float, rng: np.random.Generator, night: bool, cache: dict):
    """Brick or rendered walls with a grid of glass windows: one row per storey, bays of a drawn width."""
    bay = float(rng.uniform(2.4, 3.6))
    s, z = facade_coords(n)
    u, v = n.math("DIVIDE", s, bay), n.math("DIVIDE", z, storey)
    wide, tall = float(rng.uniform(0.45, 0.7)), float(rng.uniform(0.4, 0.6))
    vertical = n.math("LESS_THAN", n.math("ABSOLUTE", n.split(n.geometry.outputs["Normal"])[2]), 0.5)
    window = n.math(
        "MULTIPLY", n.math("MULTIPLY", n.band(u, 0.5 - wide / 2, 0.5 + wide / 2), n.band(v, 0.3, 0.3 + tall)), vertical
    )
    if rng.uniform() < 0.5:  # brick
        wall = n.tex(
            "ShaderNodeTexBrick",
            n.xyz(s, z),
            Scale=1.0,
            **{"Mortar Size": 0.01, "Brick Width": 0.25, "Row Height": 0.075},
        )
        wall.inputs["Color1"].default_value = (*colour, 1.0)
        wall.inputs["Color2"].default_value = (*(np.asarray(colour) * 0.8), 1.0)
        wall.inputs["Mortar"].default_value = (0.7, 0.7, 0.68, 1.0)
        wall_colour, relief = wall.outputs["Color"], wall.outputs["Fac"]
    else:  # render (plaster) with weathering
        wall_colour = _tint(n, colour, n.math("MULTIPLY", _grain(n, 0.3, 0.12), _grain(n, 8.0, 0.06)))
        relief = _grain(n, 8.0, 0.5)
    glass = (0.05, 0.07, 0.09, 1.0)
    n._set(bsdf.inputs["Base Color"], n.mix(window, wall_colour, glass))
    n._set(bsdf.inputs["Roughness"], n.mixf(window, 0.85, 0.05))
    n._set(bsdf.inputs["Metallic"], n.mixf(window, 0.0, 0.6))
    _bump(n, bsdf, n.math("MULTIPLY", relief, n.math("SUBTRACT", 1.0, window)), 0.3, 0.01)
    if night:  # a drawn fraction of the windows is lit, one white-noise value per window cell
        cell = n.xyz(n.math("FLOOR", u), n.math("FLOOR", v), float(rng.uniform(0, 100)))
        lit = n.math(
            "GREATER_THAN",
            n.tex("ShaderNodeTexWhiteNoise", cell, noise_dimensions="3D").outputs["Value"],
            float(rng.uniform(0.55, 0.85)),
        )
        bsdf.inputs["Emission Color"].default_value = (1.0, 0.78, 0.5, 1.0)
        n._set(bsdf.inputs["Emission Strength"], n.math("MULTIPLY", n.math("MULTIPLY", window, lit), 4.0))
