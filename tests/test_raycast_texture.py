"""The ray-cast preview's opt-in texture (render.raycast.textures): images at UVs, solid noise that moves
with its object, and nothing else changed."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation
from test_raycast import camera, obj, quad, scene

from worldgen.renderers.raycast import MODALITIES, RaycastRenderer
from worldgen.scene import Light, Material, SceneObject
from worldgen.spec import RenderSpec
from worldgen.transforms import pose_matrix

SUN_UNIT = [Light("sun", direction=(0.0, 0.0, 1.0), power=2.25)]  # head-on: ambient 0.25 + 0.75 = factor 1


def textured_quad(tmp_path, size: float = 0.4) -> SceneObject:
    """A quad facing the camera with UV (0, 0) at its (-x, -y) corner and a four-colour image: red top left,
    green top right, blue bottom left, white bottom right (image rows top to bottom = v from 1 to 0)."""
    mesh = quad(size)
    v = np.asarray(mesh.vertices)
    mesh.visual = trimesh.visual.TextureVisuals(uv=v[:, :2] / size + 0.5)
    img = np.zeros((2, 2, 3), np.uint8)
    img[0, 0], img[0, 1], img[1, 0], img[1, 1] = (255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 255)
    path = tmp_path / "four.png"
    cv2.imwrite(str(path), np.repeat(np.repeat(img, 8, 0), 8, 1)[..., ::-1])
    # camera looks down +z with image y down; flip the quad so local +y (v up) is image up
    return SceneObject(
        "tex",
        mesh,
        pose_matrix([0, 0, 2.0], Rotation.from_euler("x", 180.0, degrees=True))[None],
        1,
        1,
        Material("tex", base_color=(0.5, 0.5, 0.5), texture=str(path)),
    )


def test_uv_mode_shows_the_image_at_the_hit_uv(tmp_path):
    cam = camera(40, 40, np.eye(4))  # f = 100: the 0.4 m quad at 2 m spans 20 px around the centre
    sc = scene([textured_quad(tmp_path)], cam, SUN_UNIT)
    flat = RaycastRenderer().render(sc, 0, {"rgb"})[0]["rgb"]
    rgb = RaycastRenderer(textures="uv").render(sc, 0, {"rgb"})[0]["rgb"]
    np.testing.assert_allclose(flat[20, 20], [0.5, 0.5, 0.5], atol=1e-6)
    # quadrant centres (rows: image up = smaller row), away from the bilinear seams
    np.testing.assert_allclose(rgb[13, 13], [1, 0, 0], atol=1e-6)
    np.testing.assert_allclose(rgb[13, 26], [0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(rgb[26, 13], [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(rgb[26, 26], [1, 1, 1], atol=1e-6)
    np.testing.assert_array_equal(rgb[0, 0], flat[0, 0])  # background untouched


def test_solid_noise_moves_with_its_object_and_only_changes_rgb():
    frames = 2
    cam = camera(48, 32, np.repeat(np.eye(4)[None], frames, axis=0))
    poses = np.stack([pose_matrix([0.0, 0, 2.0]), pose_matrix([0.04, 0, 2.0])])  # 100 * 0.04 / 2 = 2 px right
    wall = obj("wall", quad(3.0), poses, 1, color=(0.6, 0.5, 0.4))
    sc = scene([wall], cam, SUN_UNIT)
    plain = RaycastRenderer().render(sc, 0, set(MODALITIES))
    noisy = RaycastRenderer(textures="all").render(sc, 0, set(MODALITIES))
    for a, b in zip(plain, noisy):
        for key in a:
            if key != "rgb":
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    rgb0, rgb1 = noisy[0]["rgb"], noisy[1]["rgb"]
    assert rgb0[..., 0].std() > 0.05  # textured, not flat
    np.testing.assert_allclose(rgb1[:, 2:], rgb0[:, :-2], atol=1e-5)  # the pattern is glued to the wall
    # the flow the renderer reports is what the texture does
    np.testing.assert_allclose(noisy[0]["flow_fw"][:, :-2, 0], 2.0, atol=1e-6)  # the last two columns leave the image
    # another instance id is another pattern
    other = obj("wall", quad(3.0), poses, 2, color=(0.6, 0.5, 0.4))
    rgb_other = RaycastRenderer(textures="all").render(scene([other], cam, SUN_UNIT), 0, {"rgb"})[0]["rgb"]
    assert np.abs(rgb_other - rgb0).mean() > 0.02
    # uv mode leaves an object without an image flat
    uv_only = RaycastRenderer(textures="uv").render(sc, 0, {"rgb"})[0]["rgb"]
    np.testing.assert_array_equal(uv_only, plain[0]["rgb"])


def test_spec_default_is_left_out_of_the_dump_and_bad_modes_fail():
    assert "raycast" not in RenderSpec().model_dump(mode="json")  # old specs keep their dataset.json bytes
    assert RenderSpec(raycast={"textures": "all"}).model_dump(mode="json")["raycast"] == {"textures": "all"}
    with pytest.raises(ValueError, match="textures"):
        RenderSpec(raycast={"textures": "photo"})
    with pytest.raises(ValueError, match="textures"):
        RaycastRenderer(textures="photo")


def checker_quad(tmp_path, size: float, texels: int, z: float = 2.0) -> SceneObject:
    """A quad facing the camera showing a black/white checkerboard of one-texel squares, ``texels`` across."""
    mesh = quad(size)
    v = np.asarray(mesh.vertices)
    mesh.visual = trimesh.visual.TextureVisuals(uv=v[:, :2] / size + 0.5)
    ii, jj = np.mgrid[:texels, :texels]
    img = (((ii + jj) % 2) * 255).astype(np.uint8)
    path = tmp_path / f"checker{texels}.png"
    cv2.imwrite(str(path), np.repeat(img[..., None], 3, -1))
    return SceneObject(
        "checker",
        mesh,
        pose_matrix([0, 0, z], Rotation.from_euler("x", 180.0, degrees=True))[None],
        1,
        1,
        Material("checker", base_color=(0.5, 0.5, 0.5), texture=str(path)),
    )


def test_minified_image_reads_the_mip_level_of_the_pixel_footprint(tmp_path):
    """A checkerboard of 128 texels on a quad 20 pixels across (6.4 texels a pixel) shows its mean, the same
    however the camera shifts by a fraction of a pixel; a point sample would show a random texel (black or
    white) that changes with the shift. Magnified (16 texels over 20 px), level 0 still shows the squares."""
    cam = camera(40, 40, np.eye(4))  # f = 100: the 0.4 m quad at 2 m spans 20 px
    minified = scene([checker_quad(tmp_path, 0.4, 128)], cam, SUN_UNIT)
    rgb = RaycastRenderer(textures="uv").render(minified, 0, {"rgb"})[0]["rgb"]
    inner = rgb[13:27, 13:27, 0]
    assert abs(float(inner.mean()) - 0.5) < 0.05 and float(inner.std()) < 0.05
    shifted = camera(40, 40, pose_matrix([0.003, 0.002, 0.0])[None])  # 0.15 x 0.1 px
    rgb2 = RaycastRenderer(textures="uv").render(
        scene([checker_quad(tmp_path, 0.4, 128)], shifted, SUN_UNIT), 0, {"rgb"}
    )
    assert float(np.abs(rgb2[0]["rgb"][13:27, 13:27, 0] - inner).max()) < 0.1

    magnified = RaycastRenderer(textures="uv").render(
        scene([checker_quad(tmp_path, 0.4, 4)], cam, SUN_UNIT), 0, {"rgb"}
    )
    squares = magnified[0]["rgb"][11:29, 11:29, 0]
    assert float(squares.min()) < 0.02 and float(squares.max()) > 0.98  # five pixels per texel: level 0
