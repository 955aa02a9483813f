"""Cycles renderer: same contract as the exact path, and its pass-derived ground truth agrees with it.

The cross-check renders the shipped pile spec at 64x48 with both renderers; tolerances are the
issue's (IoU >= 0.99 per object, depth within 0.1 % and forward-flow EPE <= 0.05 px on pixels at
least 2 px from an instance boundary).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import require_bpy
from scipy.ndimage import binary_dilation

require_bpy()

from worldgen.generators import generate_scene  # noqa: E402
from worldgen.renderers import make_renderer  # noqa: E402
from worldgen.renderers.cycles import CyclesRenderer, CyclesSettings  # noqa: E402
from worldgen.renderers.cycles.lighting import LightingOptions  # noqa: E402
from worldgen.renderers.raycast import MODALITIES, RaycastRenderer  # noqa: E402
from worldgen.scene import Camera, Light, Material, Scene, SceneObject  # noqa: E402
from worldgen.spec import load_spec  # noqa: E402
from worldgen.transforms import look_at, pose_matrix  # noqa: E402
from worldgen.validate import load_checked_spec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ALL = set(MODALITIES)
FAST = CyclesSettings(samples=2, denoiser="none")


@pytest.fixture(scope="module")
def pile():
    """Scene 0 of the shipped Cycles pile at 64x48, 3 frames, rendered once by each renderer."""
    spec = load_spec(
        ROOT / "scenespecs" / "pile_cycles.toml",
        ["camera.resolution=[64,48]", "dataset.frames=3", "render.cycles.samples=2"],
    )
    scene = generate_scene(spec, 0)
    ref = RaycastRenderer().render(scene, 0, ALL)
    cyc = make_renderer(spec).render(scene, 0, ALL)
    return scene, ref, cyc


def interior(ref: dict, cyc: dict) -> np.ndarray:
    """Surface pixels at least 2 px from an instance boundary of either renderer."""
    b = np.zeros(ref["instance"].shape, dtype=bool)
    for inst in (ref["instance"], cyc["instance"]):
        h = inst[:, 1:] != inst[:, :-1]
        v = inst[1:, :] != inst[:-1, :]
        b[:, 1:] |= h
        b[:, :-1] |= h
        b[1:, :] |= v
        b[:-1, :] |= v
    return ~binary_dilation(b, iterations=1) & np.isfinite(ref["depth"])


def test_same_contract_as_the_exact_path(pile):
    _, ref, cyc = pile
    assert len(cyc) == len(ref)
    for a, b in zip(ref, cyc):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
    assert cyc[0]["instance"].dtype == np.uint32 and cyc[0]["rgb"].dtype == np.float32
    assert np.isinf(cyc[0]["depth"][cyc[0]["instance"] == 0]).all()
    assert not cyc[0]["flow_bw_valid"].any() and not cyc[-1]["flow_fw_valid"].any()


def test_instance_masks_agree(pile):
    scene, ref, cyc = pile
    for a, b in zip(ref, cyc):
        for o in scene.objects:
            ma, mb = a["instance"] == o.instance_id, b["instance"] == o.instance_id
            if ma.sum() == 0:
                assert mb.sum() == 0
                continue
            assert (ma & mb).sum() / (ma | mb).sum() >= 0.99, o.name
        assert np.array_equal(a["semantic"], b["semantic"]) or (a["semantic"] != b["semantic"]).mean() < 0.01


def test_depth_agrees_within_a_tenth_of_a_percent(pile):
    _, ref, cyc = pile
    for a, b in zip(ref, cyc):
        m = interior(a, b)
        assert m.sum() > 0.5 * m.size
        rel = np.abs(b["depth"][m] - a["depth"][m]) / a["depth"][m]
        assert rel.max() <= 1e-3


def test_forward_and_backward_flow_agree(pile):
    _, ref, cyc = pile
    for f, (a, b) in enumerate(zip(ref, cyc)):
        m = interior(a, b)
        for key, exists in (("flow_fw", f + 1 < len(ref)), ("flow_bw", f > 0)):
            both = m & a[key + "_valid"] & b[key + "_valid"]
            if not exists:
                continue
            assert both.sum() > 0.5 * m.sum()
            # the validity masks agree away from boundaries
            assert (a[key + "_valid"][m] == b[key + "_valid"][m]).mean() >= 0.98
            epe = np.linalg.norm(a[key][both] - b[key][both], axis=-1)
            assert epe.max() <= 0.05, (key, f, epe.max())
            # and the flow is not trivially zero (the camera orbits)
            assert np.abs(a[key][both]).max() > 0.5


def test_normals_agree_away_from_edges(pile):
    _, ref, cyc = pile
    for a, b in zip(ref, cyc):
        m = interior(a, b)
        cos = np.einsum("ijk,ijk->ij", a["normals"], b["normals"])[m]
        angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        assert np.median(angle) < 0.1 and (angle < 2.0).mean() > 0.98  # crease pixels may see the other face
        assert np.allclose(np.linalg.norm(b["normals"][m], axis=-1), 1.0, atol=1e-4)


def test_rgb_is_path_traced(pile):
    _, ref, cyc = pile
    rgb = cyc[0]["rgb"]
    assert np.isfinite(rgb).all() and rgb.min() >= 0 and 0.02 < rgb.mean() < 5
    assert not np.allclose(rgb, ref[0]["rgb"], atol=0.05)  # not the Lambert preview


# --------------------------------------------------------------- small scenes with closed forms


def _cam(W=48, H=36, f=40.0, cx=None, cy=None, poses=None, **kw) -> Camera:
    K = np.array([[f, 0, W / 2 if cx is None else cx], [0, f, H / 2 if cy is None else cy], [0, 0, 1.0]])
    poses = np.stack([look_at((0.3, -2.5, 1.6), (0, 0, 0.2))] * 2) if poses is None else poses
    return Camera("cam", W, H, K, poses, **kw)


def _scene(objects, cameras, frames=2) -> Scene:
    return Scene(
        index=3,
        seed=7,
        fps=10.0,
        frames=frames,
        objects=objects,
        cameras=cameras,
        lights=[Light("sun", direction=(-0.3, 0.2, -1.0))],
        class_names=["background", "a", "b"],
    )


def _box(name, iid, centre, size=0.5, frames=2, step=(0.0, 0.0, 0.0), cls=1):
    poses = np.stack([pose_matrix(np.asarray(centre) + f * np.asarray(step)) for f in range(frames)])
    return SceneObject(
        name, trimesh.creation.box(extents=(size,) * 3), poses, iid, cls, Material(name, (0.7, 0.3, 0.2))
    )


def _ground(iid=1, frames=2):
    poses = np.repeat(pose_matrix((0, 0, -0.05))[None], frames, axis=0)
    return SceneObject("ground", trimesh.creation.box(extents=(10, 10, 0.1)), poses, iid, 2, Material("g"))


def test_ids_are_exact_beyond_blender_pass_index_range():
    """pass_index stops at 32767: ids carry over into the material index, exact and uint32."""
    scene = _scene([_ground(70001), _box("box", 300, (0, 0, 0.25))], [_cam()])
    out = CyclesRenderer(FAST).render(scene, 0, {"instance", "semantic"})[0]
    ref = RaycastRenderer().render(scene, 0, {"instance"})[0]
    assert set(np.unique(out["instance"])) == {0, 300, 70001}
    assert (out["instance"] == ref["instance"]).mean() > 0.99
    assert set(np.unique(out["semantic"][out["instance"] == 70001])) == {2}


def test_principal_point_and_moving_object_match_the_exact_path():
    """Off-centre principal point (lens shift) and an object moving +x: masks, depth, flow agree."""
    cam = _cam(cx=20.0, cy=21.5)
    scene = _scene([_ground(), _box("box", 2, (0, 0, 0.25), step=(0.08, 0.0, 0.0))], [cam])
    mods = {"instance", "depth", "flow_fw"}
    out = CyclesRenderer(FAST).render(scene, 0, mods)[0]
    ref = RaycastRenderer().render(scene, 0, mods)[0]
    m = interior(ref, out)
    assert ((out["instance"] == 2) == (ref["instance"] == 2)).mean() > 0.995
    np.testing.assert_allclose(out["depth"][m], ref["depth"][m], rtol=1e-3)
    both = m & out["flow_fw_valid"] & ref["flow_fw_valid"] & (ref["instance"] == 2)
    assert both.sum() > 20
    np.testing.assert_allclose(out["flow_fw"][both], ref["flow_fw"][both], atol=0.05)
    assert (ref["flow_fw"][both][:, 0] > 0.5).all()  # +x in world is to the right in this view


def test_stereo_pair_renders_the_camera_it_is_given():
    left = np.stack([look_at((-0.06, -2.5, 1.2), (-0.06, 0, 0.2))] * 2)
    right = np.stack([look_at((0.06, -2.5, 1.2), (0.06, 0, 0.2))] * 2)
    scene = _scene([_ground(), _box("box", 2, (0, 0, 0.25))], [_cam(poses=left), _cam(poses=right)])
    for c in (0, 1):
        out = CyclesRenderer(FAST).render(scene, c, {"instance", "depth"})[0]
        ref = RaycastRenderer().render(scene, c, {"instance", "depth"})[0]
        assert (out["instance"] == ref["instance"]).mean() > 0.99
    a = CyclesRenderer(FAST).render(scene, 0, {"instance"})[0]["instance"]
    b = CyclesRenderer(FAST).render(scene, 1, {"instance"})[0]["instance"]
    assert not np.array_equal(a, b)  # a 12 cm baseline shifts the box


def test_rerun_is_bit_identical_and_seed_matters():
    scene = _scene([_ground(), _box("box", 2, (0, 0, 0.25))], [_cam()])
    r = CyclesRenderer(CyclesSettings(samples=4, denoiser="none"))
    a = r.render(scene, 0, {"rgb", "depth"})
    b = r.render(scene, 0, {"rgb", "depth"})
    for x, y in zip(a, b):
        assert np.array_equal(x["rgb"], y["rgb"]) and np.array_equal(x["depth"], y["depth"])
    c = CyclesRenderer(CyclesSettings(samples=4, denoiser="none", seed=1)).render(scene, 0, {"rgb"})
    assert not np.array_equal(a[0]["rgb"], c[0]["rgb"])
    assert not np.array_equal(a[0]["rgb"], a[1]["rgb"])  # animated seed: noise changes per frame


def test_temp_files_are_always_removed(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    scene = _scene([_ground(), _box("box", 2, (0, 0, 0.25))], [_cam()])
    CyclesRenderer(FAST).render(scene, 0, {"rgb", "depth"})
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="unknown modalities"):
        CyclesRenderer(FAST).render(scene, 0, {"colour"})
    assert list(tmp_path.iterdir()) == []


def test_weather_changes_rgb_but_not_ground_truth():
    """Fog and rain are visible in the RGB; GT comes from a clear render of the same scene."""
    scene = _scene([_ground(), _box("box", 2, (0, 0, 0.25))], [_cam()])
    mods = {"rgb", "depth", "instance"}
    clear = CyclesRenderer(FAST).render(scene, 0, mods)[0]
    for weather in ("fog", "rain"):
        s = CyclesSettings(samples=2, denoiser="none", lighting=LightingOptions(weather=weather, rain_drops=400))
        out = CyclesRenderer(s).render(scene, 0, mods)[0]
        assert np.array_equal(out["instance"], clear["instance"]), weather
        np.testing.assert_allclose(out["depth"], clear["depth"], rtol=1e-6)
        changed = np.abs(out["rgb"] - clear["rgb"]).max(axis=-1) > 0.01
        assert changed.mean() > 0.03, weather


def test_depth_of_field_and_motion_blur_keep_ground_truth_sharp():
    cam = _cam(fstop=0.5, focus_distance=0.5)  # strongly defocused box
    scene = _scene([_ground(), _box("box", 2, (0, 0, 0.25), step=(0.2, 0, 0))], [cam])
    ref = RaycastRenderer().render(scene, 0, {"instance"})[0]
    s = CyclesSettings(samples=8, denoiser="none", motion_blur=0.5)
    out = CyclesRenderer(s).render(scene, 0, {"rgb", "instance"})[0]
    assert (out["instance"] == ref["instance"]).mean() > 0.99
    sharp = CyclesRenderer(CyclesSettings(samples=8, denoiser="none")).render(scene, 0, {"rgb"})[0]["rgb"]
    grad = lambda im: np.abs(np.diff(im.mean(-1), axis=1)).mean()  # noqa: E731
    assert grad(out["rgb"]) < grad(sharp)


def test_presets_and_sky_render():
    scene = _scene([_ground(), _box("box", 2, (0, 0, 0.25))], [_cam(W=24, H=18, f=20.0)])
    means = {}
    for preset in ("midday", "sunset", "night"):
        s = CyclesSettings(samples=2, denoiser="none", lighting=LightingOptions(preset=preset, sky="sky_texture"))
        means[preset] = CyclesRenderer(s).render(scene, 0, {"rgb"})[0]["rgb"].mean(axis=(0, 1))
    assert means["night"].sum() < 0.1 * means["sunset"].sum() < 0.1 * means["midday"].sum() * 10
    assert means["midday"].sum() > means["sunset"].sum() > means["night"].sum()
    assert means["sunset"][0] > means["sunset"][2]  # warm light at sunset


def test_missing_hdri_is_one_clear_error(tmp_path):
    scene = _scene([_ground()], [_cam(W=16, H=12, f=10.0)])
    s = CyclesSettings(samples=1, denoiser="none", lighting=LightingOptions(sky="hdri", hdri=str(tmp_path / "no.exr")))
    with pytest.raises(FileNotFoundError, match="hdri: no such file"):
        CyclesRenderer(s).render(scene, 0, {"rgb"})


def test_spec_selects_cycles_with_its_settings():
    spec = load_spec(
        ROOT / "scenespecs" / "pile.toml",
        ["render.renderer=cycles", "render.cycles.samples=3", "render.cycles.fast_gi=true"],
    )
    r = make_renderer(spec)
    assert r.name == "cycles" and r.settings.samples == 3 and r.settings.fast_gi
    assert math.isclose(r.boundary_depth_jump, spec.outputs.boundary_depth_jump)


@pytest.mark.parametrize("model", ["orthographic", "fisheye_equidistant", "fisheye_equisolid", "equirectangular"])
def test_camera_models_match_the_exact_path(model):
    """Every projection model (worldgen.camera_models) renders in Cycles as the ray-cast path sees it."""
    from worldgen import camera_models as cm

    W, H = 40, 28
    Ks = {
        "orthographic": np.array([[8.0, 0, 21.0], [0, 8.0, 13.5], [0, 0, 1]]),
        "equirectangular": cm.full_panorama_K(W, H),
    }
    K = Ks.get(model, cm.fisheye_K(model, W, H, math.radians(180)) if model != "orthographic" else None)
    poses = np.stack([look_at((0.05 * f, -1.0, 0.8), (0.3, 1.0, 0.5)) for f in range(2)])
    cam = Camera("c", W, H, K, poses, model=model, max_angle=math.pi / 2 if "fisheye" in model else math.pi)
    room = SceneObject(
        "room",
        trimesh.creation.box(extents=(6, 6, 4)),
        np.repeat(pose_matrix((0, 0, 1.0))[None], 2, 0),
        1,
        1,
        Material("room"),
    )
    scene = _scene([room, _box("box", 2, (0.5, 1.2, 0.3), size=0.6, step=(0.05, 0, 0))], [cam])
    mods = {"depth", "instance", "flow_fw"}
    ref = RaycastRenderer().render(scene, 0, mods)[0]
    out = CyclesRenderer(FAST).render(scene, 0, mods)[0]
    assert (np.isfinite(out["depth"]) == np.isfinite(ref["depth"])).mean() > 0.995
    assert (out["instance"] == ref["instance"]).mean() > 0.99
    m = interior(ref, out)
    np.testing.assert_allclose(out["depth"][m], ref["depth"][m], rtol=1e-3)
    both = m & out["flow_fw_valid"] & ref["flow_fw_valid"]
    assert both.sum() > 0.3 * m.sum()
    epe = np.linalg.norm(out["flow_fw"][both] - ref["flow_fw"][both], axis=-1)
    assert epe.max() <= 0.05 and np.abs(ref["flow_fw"][both]).max() > 0.2
    if "fisheye" in model:
        assert not np.isfinite(out["depth"][0, 0])  # outside the image circle


def test_variational_texture_mapping_gives_structurally_different_variants():
    """Thesis §4.2.2: relief strengths drawn from the ranges, height maps with white noise: one mesh,
    different variants; photos from scikit-image warp onto objects. Ground truth is unchanged."""
    from worldgen.renderers.cycles import materials
    from worldgen.renderers.cycles.materials import MaterialOptions

    rng = np.random.default_rng(0)
    h1, h2 = materials.height_map(rng, 32, 0.1), materials.height_map(rng, 32, 0.1)
    assert h1.shape == (32, 32) and not np.allclose(h1, h2)
    noise = materials.height_map(np.random.default_rng(1), 32, 0.5) - materials.height_map(
        np.random.default_rng(1), 32, 0.0
    )
    assert 0.4 < noise.std() < 0.6  # the additive white Gaussian noise has the requested sigma

    cam = _cam(W=40, H=30, f=45.0, poses=np.stack([look_at((0, -1.6, 0.9), (0, 0, 0.25))] * 2))
    scene = _scene([_ground(), _box("a", 2, (-0.32, 0, 0.25)), _box("b", 3, (0.32, 0, 0.25))], [cam])
    plain = CyclesRenderer(FAST).render(scene, 0, {"rgb", "depth", "instance"})[0]
    opts = MaterialOptions(
        displacement=(0.005, 0.02), normal_strength=(0.3, 1.0), noise_sigma=0.2, photo=0.5, procedural=0.5
    )
    renderer = CyclesRenderer(CyclesSettings(samples=2, denoiser="none", materials=opts))
    out = renderer.render(scene, 0, {"rgb", "depth", "instance"})[0]
    assert np.array_equal(out["instance"], plain["instance"])
    np.testing.assert_allclose(out["depth"], plain["depth"], rtol=1e-6)
    for iid in (2, 3):
        m = out["instance"] == iid
        assert np.abs(out["rgb"][m] - plain["rgb"][m]).mean() > 0.02  # textured/relief differs from plain
    # the two boxes share a mesh but got different relief strengths
    from worldgen.renderers.cycles import process

    def built_reliefs(bpy) -> list[tuple]:
        renderer.build(bpy, scene, 0)
        return [tuple(m["worldgen_relief"]) for m in bpy.data.materials if "worldgen_relief" in m]

    reliefs = process.blender(built_reliefs)
    assert len(reliefs) == 3 and len(set(reliefs)) == 3
    for strength, distance in reliefs:
        assert 0.3 <= strength <= 1.0 and 0.005 <= distance <= 0.02


def test_photo_folder_textures(tmp_path):
    import cv2

    img = np.zeros((16, 16, 3), np.uint8)
    img[:, :8] = (255, 0, 0)
    cv2.imwrite(str(tmp_path / "stripes.png"), img)
    from worldgen.renderers.cycles import materials

    assert materials.photo_pool(str(tmp_path)) == [str(tmp_path / "stripes.png")]
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no images in"):
        materials.photo_pool(str(tmp_path / "empty"))


def test_sun_keyframes():  # night street lights: tests/test_pictures.py
    from worldgen.renderers.cycles.lighting import SunKey

    cam = _cam(W=24, H=18, f=20.0)
    scene = _scene([_ground(), _box("box", 2, (0, 0, 0.25))], [cam])
    keys = (SunKey(0, power=3.0, temperature=6500), SunKey(1, power=0.5, temperature=3000))
    s = CyclesSettings(samples=2, denoiser="none", lighting=LightingOptions(sun_keyframes=keys))
    f0, f1 = (o["rgb"] for o in CyclesRenderer(s).render(scene, 0, {"rgb"}))
    assert f1.mean() < 0.6 * f0.mean()
    assert f1[..., 0].mean() / f1[..., 2].mean() > f0[..., 0].mean() / f0[..., 2].mean()  # warmer at 3000 K


@pytest.mark.parametrize(
    "override, message",
    [
        ("render.cycles.denoiser=optix", "render.cycles: denoiser = 'optix' needs an NVIDIA device"),
        ("render.cycles.lighting.sky=hdri", "render.cycles.lighting: sky = 'hdri' and hdri = FILE go together"),
        ('render.cycles.lighting.hdri="nope.exr"', "render.cycles.lighting"),
        ("render.cycles.materials.photo=0.8", "procedural \\+ photo must be <= 1"),
        ("render.cycles.samples=0", "render.cycles.samples"),
        ("render.cycles.colour=1", "render.cycles.colour: unknown key"),
    ],
)
def test_cycles_spec_errors_are_one_line(override, message):
    from worldgen.spec import SpecError

    with pytest.raises(SpecError, match=message) as e:
        load_checked_spec(ROOT / "scenespecs" / "pile_cycles.toml", [override])
    assert "\n" not in str(e.value)


def test_missing_hdri_file_fails_validation(tmp_path):
    from worldgen.spec import SpecError

    with pytest.raises(SpecError, match="render.cycles.lighting.hdri: no such file"):
        load_checked_spec(
            ROOT / "scenespecs" / "pile_cycles.toml",
            ["render.cycles.lighting.sky=hdri", f'render.cycles.lighting.hdri="{tmp_path / "sky.exr"}"'],
        )


def test_dynamic_focal_length_matches_the_exact_path():
    """Per-frame K (zoom) is keyframed on the Blender lens: masks, depth and the zoom flow agree."""
    W, H = 40, 30
    Ks = np.stack([np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]]) for f in (30.0, 36.0, 45.0)])
    poses = np.stack([look_at((0.3, -2.5, 1.6), (0, 0, 0.2))] * 3)
    cam = Camera("zoom", W, H, Ks[0], poses, K_frames=Ks)
    scene = _scene([_ground(frames=3), _box("box", 2, (0, 0, 0.25), frames=3)], [cam], frames=3)
    mods = {"instance", "depth", "flow_fw"}
    ref = RaycastRenderer().render(scene, 0, mods)
    out = CyclesRenderer(FAST).render(scene, 0, mods)
    for f in (0, 1):
        a, b = ref[f], out[f]
        assert (a["instance"] == b["instance"]).mean() > 0.99
        m = interior(a, b)
        both = m & a["flow_fw_valid"] & b["flow_fw_valid"]
        assert both.sum() > 0.3 * m.sum()
        np.testing.assert_allclose(b["flow_fw"][both], a["flow_fw"][both], atol=0.05)
    assert (out[2]["instance"] == 2).sum() > 1.8 * (out[0]["instance"] == 2).sum()  # zoomed in


def test_hdri_world_lights_and_shows_in_the_background(tmp_path):
    import cv2

    hdr = tmp_path / "sky.hdr"
    colour = np.array([0.2, 0.4, 0.8], np.float32)  # linear RGB
    cv2.imwrite(str(hdr), np.tile(colour[::-1], (8, 16, 1)))  # OpenCV writes BGR
    scene = _scene([_box("box", 2, (0, 0, 0.25))], [_cam(W=24, H=18, f=20.0)])
    s = CyclesSettings(
        samples=2, denoiser="none", lighting=LightingOptions(sky="hdri", hdri=str(hdr), hdri_strength=2.0)
    )
    out = CyclesRenderer(s).render(scene, 0, {"rgb", "instance"})[0]
    np.testing.assert_allclose(out["rgb"][out["instance"] == 0].mean(axis=0), 2.0 * colour, rtol=0.02)


# --------------------------------------------------------------- per-frame visibility


def _iou_per_object(scene, ref, cyc):
    """Per frame, every object's instance mask agrees (IoU >= 0.99), including objects absent from that frame."""
    for k, (a, b) in enumerate(zip(ref, cyc)):
        for o in scene.objects:
            ma, mb = a["instance"] == o.instance_id, b["instance"] == o.instance_id
            if not o.visible_at(k):
                assert not ma.any() and not mb.any(), (o.name, k)
            if ma.sum() == 0:
                assert mb.sum() == 0, (o.name, k)
                continue
            assert (ma & mb).sum() / (ma | mb).sum() >= 0.99, (o.name, k)


def test_object_that_appears_at_frame_1_matches_the_exact_path():
    """hide_render is keyed per frame: absent at frame 0 (the ground shows through), present from frame 1;
    flow back into frame 0, where it was absent, is invalid in both renderers."""
    frames = 3
    cam = _cam(poses=np.stack([look_at((0.3, -2.5, 1.6), (0, 0, 0.2))] * frames))
    box = _box("box", 2, (0, 0, 0.25), frames=frames, step=(0.05, 0.0, 0.0))
    box.visible = np.array([False, True, True])
    box.__post_init__()
    scene = _scene([_ground(frames=frames), box], [cam], frames=frames)
    mods = {"instance", "depth", "flow_fw", "flow_bw"}
    out = CyclesRenderer(FAST).render(scene, 0, mods)
    ref = RaycastRenderer().render(scene, 0, mods)
    _iou_per_object(scene, ref, out)
    assert (ref[0]["instance"] == 2).sum() == 0 and (ref[1]["instance"] == 2).sum() > 40
    m = interior(ref[0], out[0])
    np.testing.assert_allclose(out[0]["depth"][m], ref[0]["depth"][m], rtol=1e-3)  # the ground where the box will be
    on_box = ref[1]["instance"] == 2
    assert not ref[1]["flow_bw_valid"][on_box].any()  # Cycles' 1 % depth test may pass where the box meets the ground
    assert not out[1]["flow_bw_valid"][on_box & interior(ref[1], out[1])].any()
    both = interior(ref[1], out[1]) & on_box & ref[1]["flow_fw_valid"] & out[1]["flow_fw_valid"]
    assert both.sum() > 10
    np.testing.assert_allclose(out[1]["flow_fw"][both], ref[1]["flow_fw"][both], atol=0.05)
    # the ground behind the box's place at frame 0 is hidden at frame 1: no forward flow there
    covered = (ref[1]["instance"] == 2) & (ref[0]["instance"] == 1)
    assert covered.sum() > 20 and not ref[0]["flow_fw_valid"][covered & interior(ref[1], out[1])].any()


def test_fragmentation_instances_match_the_exact_path():
    """The shipped fragmentation spec (a bullet through a can) at 64x48: one id for the can before the break,
    the fragments' ids after it, the same in both renderers in every frame."""
    from conftest import SPECS

    shot = [
        "generator.fragmentation.physics.gravity=0",
        "generator.fragmentation.projectile.speed=15",
        "generator.fragmentation.targets=['library:can:1']",
        "generator.fragmentation.projectile.aim=[0,0,0]",
        "generator.fragmentation.projectile.start=[-0.6,0,0.06]",
        "dataset.frames=5",
        "camera.resolution=[64,48]",
    ]
    scene = generate_scene(load_spec(SPECS / "fragmentation.toml", shot), 0)
    frags = [o for o in scene.objects if o.parent is not None]
    d = frags[0].detached_from
    assert 0 < d < scene.frames
    mods = {"instance", "depth"}
    out = CyclesRenderer(FAST).render(scene, 0, mods)
    ref = RaycastRenderer().render(scene, 0, mods)
    _iou_per_object(scene, ref, out)
    (can,) = [o for o in scene.objects if o.name == "can"]
    assert (out[d - 1]["instance"] == can.instance_id).sum() > 50 and (out[d]["instance"] == can.instance_id).sum() == 0
    assert len(set(np.unique(out[d]["instance"]).tolist()) & {o.instance_id for o in frags}) >= 3


def test_any_thread_may_render_and_the_process_exits_cleanly():
    """bpy 5.0.1 driven from a second thread of a process segfaults or hangs Blender, and a Blender started on a
    thread other than the main one segfaulted at the interpreter's exit: every render goes to the process's one
    Blender thread, from the main thread, from new threads one after the other and from two threads at once, with
    the same result, and the process exits with 0 and nothing on stderr but the pyvista import's noise (a
    subprocess: this one's Blender must not be the one that exits)."""
    import subprocess
    import sys

    script = """
import threading
from worldgen.generators import generate_scene
from worldgen.renderers import make_renderer
from worldgen.spec import load_spec
sets = ["render.cycles.samples=1", "dataset.frames=1", "camera.resolution=[16,12]"]
spec = load_spec("scenespecs/pile_cycles.toml", sets)
r, scene = make_renderer(spec), generate_scene(spec, 0)
depths = []
def render():
    depths.append(r.render(scene, 0, {"depth"})[0]["depth"].tobytes())
render()
for _ in range(2):
    t = threading.Thread(target=render)
    t.start()
    t.join()
both = [threading.Thread(target=render) for _ in range(2)]
for t in both:
    t.start()
for t in both:
    t.join()
print(len(depths), len(set(depths)), threading.active_count())
"""
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split() == ["5", "1", "2"]  # five renders, one result; the main and the Blender thread left
    noise = [line for line in run.stderr.splitlines() if "pyvista" not in line]
    assert not any("Traceback" in line or "Error" in line for line in noise), run.stderr[-2000:]


def test_bpy_imported_elsewhere_first_is_a_one_line_error():
    """Blender runs on the thread that imported bpy: imported by other code first, the renderer cannot drive it and
    says so instead of crashing (a subprocess: this one's bpy is imported already)."""
    import subprocess
    import sys

    script = """
import bpy
from worldgen.renderers.cycles import process
try:
    process.blender(lambda bpy: None)
except RuntimeError as e:
    print(e)
"""
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "bpy was imported before WorldGen's first Cycles render" in run.stdout


def test_blender_work_may_ask_for_blender_again():
    """Work on the Blender thread that calls ``blender`` again runs there at once instead of waiting for itself."""
    import threading

    from worldgen.renderers.cycles import process

    def outer(bpy):
        return process.blender(lambda bpy2: (bpy2 is bpy, threading.get_ident()))

    result: list = []
    caller = threading.Thread(target=lambda: result.append(process.blender(outer)), daemon=True)
    caller.start()
    caller.join(timeout=120)  # waiting for itself, it would never return
    assert result, "blender() called from the Blender thread waited for itself"
    same, ident = result[0]
    assert same and ident not in (threading.get_ident(), caller.ident)
