"""What a new user sees: weather that scales with the scene, no black surfaces, a pile that settles.

Cycles tests run at tiny resolutions with a few samples (the CPU is shared); they check physics
of light (fog transmittance), not looks.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import require_bpy

require_bpy()

from worldgen.renderers.cycles import CyclesRenderer, CyclesSettings, passes, process  # noqa: E402
from worldgen.renderers.cycles.lighting import LightingOptions, fog_sigma  # noqa: E402
from worldgen.scene import Camera, Light, Material, Scene, SceneObject  # noqa: E402
from worldgen.transforms import look_at, pose_matrix  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _wall_scene(distance: float) -> Scene:
    """A camera 1.5 distance-units up, looking level at a wall ``distance`` metres away (+y)."""
    h = 1.5 * distance / 10
    cam_pose = look_at((0.0, 0.0, h), (0.0, distance, h))
    W, H = 24, 18
    K = np.array([[20.0, 0, W / 2], [0, 20.0, H / 2], [0, 0, 1.0]])
    wall = trimesh.creation.box(extents=(distance * 2, distance * 0.01, distance * 2))
    obj = SceneObject("wall", wall, pose_matrix((0.0, distance * 1.005, h))[None], 1, 1, Material("wall", (0, 0, 0)))
    return Scene(
        index=0,
        seed=1,
        fps=10.0,
        frames=1,
        objects=[obj],
        cameras=[Camera("cam", W, H, K, cam_pose[None])],
        lights=[Light("sun", direction=(0.2, 0.3, -1.0))],
        class_names=["background", "wall"],
        background_color=(0.0, 0.0, 0.0),
    )


def _emission_seen(scene: Scene, settings: CyclesSettings) -> np.ndarray:
    """Cycles' Emit pass of frame 0 with the wall made a unit emitter: the transmittance to it."""
    renderer = CyclesRenderer(settings)

    def emission(bpy) -> np.ndarray:
        renderer.build(bpy, scene, 0)
        bsdf = bpy.data.objects["wall"].material_slots[0].material.node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Emission Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        bsdf.inputs["Emission Strength"].default_value = 1.0
        bpy.context.scene.view_layers[0].use_pass_emit = True
        with process.private_folder() as tmp:
            return passes.read_layers(process.render_animation(bpy, tmp, 1)[0])["Emission"][..., :3]

    return process.blender(emission)


@pytest.mark.parametrize("distance", [2.0, 200.0])  # pile scale, city scale
def test_fog_attenuates_as_exp_minus_sigma_d_at_every_scale(distance):
    settings = CyclesSettings(samples=64, denoiser="none", lighting=LightingOptions(weather="fog"))
    scene = _wall_scene(distance)
    sigma = fog_sigma(scene, 0, settings.lighting)
    assert 0.2 < math.exp(-sigma * distance) < 0.8  # visible fog, not a black frame or a faint haze
    cam = scene.cameras[0]
    u, v = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
    K = cam.K
    path = distance * np.sqrt(((u - K[0, 2]) / K[0, 0]) ** 2 + ((v - K[1, 2]) / K[1, 1]) ** 2 + 1.0)  # to the wall
    clear = _emission_seen(scene, CyclesSettings(samples=1, denoiser="none")).mean(axis=-1)
    foggy = _emission_seen(scene, settings).mean(axis=-1)
    np.testing.assert_allclose(clear, 1.0, rtol=1e-3)
    assert foggy.mean() == pytest.approx(np.exp(-sigma * path).mean(), rel=0.1)
    near, far = path < np.median(path), path >= np.median(path)  # and it falls with distance, as exp(-sigma d)
    assert foggy[far].mean() / foggy[near].mean() == pytest.approx(
        np.exp(-sigma * path[far]).mean() / np.exp(-sigma * path[near]).mean(), rel=0.1
    )


def test_fog_density_from_the_spec_is_absolute():
    scene = _wall_scene(20.0)
    assert fog_sigma(scene, 0, LightingOptions(weather="fog", fog_density=0.3)) == 0.3
    assert fog_sigma(_wall_scene(200.0), 0, LightingOptions()) == pytest.approx(
        fog_sigma(_wall_scene(2.0), 0, LightingOptions()) / 100, rel=1e-6
    )


def _black_surfaces(spec_path: Path, weather: str) -> list[str]:
    """Objects of scene 0 (frame 0) whose visible pixels are mostly black under the midday preset."""
    from worldgen.generators import generate_scene
    from worldgen.renderers import make_renderer
    from worldgen.spec import load_spec

    spec = load_spec(
        spec_path,
        [
            'render.renderer="cycles"',
            "dataset.frames=1",
            "camera.resolution=[64,48]",
            "render.cycles.samples=4",
            'render.cycles.denoiser="none"',
            'render.cycles.lighting.preset="midday"',
            f'render.cycles.lighting.weather="{weather}"',
        ],
    )
    scene = generate_scene(spec, 0)
    out = make_renderer(spec).render(scene, 0, {"rgb", "instance"})[0]
    black = out["rgb"].max(axis=-1) < 0.01
    names = {o.instance_id: o.name for o in scene.objects}
    ids, counts = np.unique(out["instance"], return_counts=True)
    return [
        f"{names[i]}: {black[out['instance'] == i].mean():.0%} of {n} px"
        for i, n in zip(ids, counts)
        if i and n >= 4 and black[out["instance"] == i].mean() > 0.5
    ]


SHIPPED = sorted((ROOT / "scenespecs").glob("*.toml"))


@pytest.mark.parametrize("spec", SHIPPED, ids=lambda p: p.stem)
def test_no_visible_surface_renders_black_at_midday(spec):
    assert _black_surfaces(spec, "clear") == []


@pytest.mark.parametrize("weather", ["cloudy", "fog", "rain"])
@pytest.mark.parametrize("spec", ["pile.toml", "city.toml"])
def test_no_visible_surface_renders_black_whatever_the_weather(spec, weather):
    assert _black_surfaces(ROOT / "scenespecs" / spec, weather) == []


def test_night_street_light_is_a_lamp_on_a_pole():
    """Only the lamp's glass glows (not the pole) and the spot under it lights a pool of street."""
    from worldgen.generators.city.furniture import street_light_mesh

    W, H = 64, 48
    K = np.array([[40.0, 0, W / 2], [0, 40.0, H / 2], [0, 0, 1.0]])
    below = Camera("below", W, H, K, look_at((1.1, -2.5, 1.5), (1.1, 0.0, 5.8))[None])
    above = Camera("above", W, H, K, look_at((8.0, -8.0, 9.0), (1.1, 0.0, 0.0))[None])
    ground = SceneObject(
        "ground",
        trimesh.creation.box(extents=(40, 40, 0.1)),
        pose_matrix((0, 0, -0.05))[None],
        1,
        2,
        Material("ground", (0.5, 0.5, 0.5)),
    )
    lamp = SceneObject(
        "lamp", street_light_mesh(), pose_matrix((0.0, 0.0, 0.0))[None], 2, 1, Material("lamp", (0.35, 0.36, 0.38))
    )
    scene = Scene(
        index=0,
        seed=1,
        fps=10.0,
        frames=1,
        objects=[ground, lamp],
        cameras=[below, above],
        lights=[Light("sun")],
        class_names=["background", "street_light", "ground"],
    )
    s = CyclesSettings(samples=16, lighting=LightingOptions(preset="night"))
    out = CyclesRenderer(s).render(scene, 0, {"rgb", "instance"})[0]
    lum, mask = out["rgb"].mean(axis=-1), out["instance"] == 2
    assert lum[mask].max() > 5.0  # the glass shines ...
    assert (lum[mask] > 1.0).mean() < 0.3  # ... and the pole and arm do not
    out = CyclesRenderer(s).render(scene, 1, {"rgb", "instance", "depth"})[0]
    lum = out["rgb"].mean(axis=-1)
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    world = (rays * out["depth"][..., None]) @ above.poses[0][:3, :3].T + above.poses[0][:3, 3]
    r = np.hypot(world[..., 0] - 1.1, world[..., 1])  # distance from the point under the lamp
    street = out["instance"] == 1
    pool, dark = street & (r < 2.5), street & (r > 8.0)
    assert pool.sum() > 20 and dark.sum() > 20
    assert lum[pool].mean() > 5 * lum[dark].mean()


def test_quiet_cycles_render_prints_nothing(tiny_spec_path, tmp_path):
    """--quiet: not even Cycles' "CUEW initialization failed" probe on machines without CUDA."""
    import subprocess
    import sys

    cmd = [
        sys.executable,
        "-m",
        "worldgen.cli.main",
        "render",
        str(tiny_spec_path),
        "--out",
        str(tmp_path / "o"),
        "--quiet",
        "--workers",
        "1",
        "--renderer",
        "cycles",
        "--set",
        "render.cycles.samples=1",
        "--set",
        "dataset.scenes=1",
        "--set",
        "dataset.frames=1",
        "--set",
        "camera.resolution=[16,12]",
    ]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "CUEW" not in run.stdout + run.stderr
    assert run.stdout == ""


def _facade_profile(storey: float, preset: str) -> np.ndarray:
    """Mean luminance per image row over a 12 m facade seen head-on (20 m wide, 25 m away)."""
    W, H = 64, 48
    K = np.array([[80.0, 0, W / 2], [0, 80.0, H / 2], [0, 0, 1.0]])
    cam = Camera("cam", W, H, K, look_at((0.0, -30.0, 6.0), (0.0, 0.0, 6.0))[None])
    walls = trimesh.creation.box(extents=(20, 10, 12))
    walls.apply_translation((0, 0, 6))
    building = SceneObject(
        "b", walls, pose_matrix((0, 0, 0))[None], 1, 1, Material("building", (0.7, 0.6, 0.5), storey_height=storey)
    )
    ground = SceneObject(
        "g", trimesh.creation.box(extents=(100, 100, 0.1)), pose_matrix((0, 0, -0.05))[None], 2, 2, Material("g")
    )
    scene = Scene(
        index=0,
        seed=0,
        fps=10.0,
        frames=1,
        objects=[building, ground],
        cameras=[cam],
        lights=[Light("sun", direction=(0.3, 0.8, -0.6))],
        class_names=["background", "building", "ground"],
    )
    out = CyclesRenderer(CyclesSettings(samples=8, lighting=LightingOptions(preset=preset))).render(
        scene, 0, {"rgb", "instance"}
    )[0]
    rows = np.nonzero((out["instance"] == 1)[:, W // 2])[0]
    return out["rgb"].mean(axis=-1)[rows.min() : rows.max() + 1, 8:56].mean(axis=1)


def _dark_bands(profile: np.ndarray) -> int:
    dark = profile < (profile.min() + profile.max()) / 2
    return int(np.count_nonzero(dark[1:] & ~dark[:-1]) + dark[0])


@pytest.mark.parametrize("storey, rows", [(3.0, 4), (4.0, 3)])
def test_facades_have_a_row_of_windows_per_storey(storey, rows):
    assert _dark_bands(_facade_profile(storey, "midday")) == rows  # glass is darker than the wall by day


def test_windows_light_up_at_night():
    day, night = _facade_profile(3.0, "midday"), _facade_profile(3.0, "night")
    assert night.max() > 0.5 * day.max()  # lit windows shine as bright as the sunlit wall ...
    assert np.median(night) < 0.1 * np.median(day)  # ... in a dark facade
