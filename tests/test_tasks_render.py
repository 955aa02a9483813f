"""Task scenes through both renderers, the shard writer and the preview: masks agree, keys are in the NPZ."""

from __future__ import annotations

import glob

import cv2
import numpy as np
import pytest
from conftest import SPECS
from test_tasks_gap import iou, rasterise

from worldgen.cli.main import main
from worldgen.generators import generate_scene
from worldgen.renderers import make_renderer
from worldgen.spec import load_spec
from worldgen.tasks import TASK_MODALITIES, add_task_outputs

TASKS = {"gap": "gap_mask", "forest": "free_mask", "dodge": "imo_mask"}
FRAMES = {"gap": 2, "forest": 2, "dodge": 16}


def _frames(name: str, renderer: str):
    spec = load_spec(
        SPECS / f"{name}.toml",
        [
            f"dataset.frames={FRAMES[name]}",
            "camera.resolution=[64,48]",
            f'render.renderer="{renderer}"',
            "render.cycles.samples=2",
        ],
    )
    scene = generate_scene(spec, 0)
    frames = make_renderer(spec).render(scene, 0, {"depth", "instance", "rgb"})
    add_task_outputs(scene, 0, frames)
    return scene, frames


@pytest.mark.parametrize("name", sorted(TASKS))
def test_task_masks_agree_between_renderers(name):
    scene, exact = _frames(name, "raycast")
    _, cycles = _frames(name, "cycles")
    mask = TASKS[name]
    shown = 0
    for f, (a, b) in enumerate(zip(exact, cycles)):
        assert set(TASK_MODALITIES[name]) <= set(b)
        assert b["rgb"].std() > 0.001  # Cycles rendered a picture, not a blank
        if a[mask].any():
            shown += 1
            assert iou(a[mask], b[mask]) >= 0.97
        if name == "gap":
            assert iou(b["gap_mask"], rasterise(scene, f)) >= 0.97  # Cycles' passes at pixel centres
    assert shown >= 1


def test_task_dataset_npz_keys_and_preview_columns(tmp_path):
    out = tmp_path / "gap"
    assert (
        main(
            [
                "render",
                str(SPECS / "gap.toml"),
                "--out",
                str(out),
                "--quiet",
                "--workers",
                "1",
                "--set",
                "dataset.scenes=1",
                "--set",
                "dataset.frames=2",
                "--set",
                "camera.resolution=[48,36]",
            ]
        )
        == 0
    )
    z = np.load(sorted(glob.glob(str(out / "shards" / "*" / "*.npz")))[0])
    off = z["gap_polygon_offsets"]
    assert off[0] == 0 and off[-1] == len(z["gap_polygons"]) and len(z["gap_circle_radii"]) == len(off) - 1
    assert np.allclose(z["gap_clearance"], z["gap_circle_radii"] - z["robot_radius"])
    n, d = z["gap_wall_plane"][:3], z["gap_wall_plane"][3]
    assert np.allclose(z["gap_polygons"] @ n + d, 0) and np.allclose(z["gap_circle_centres"] @ n + d, 0)
    assert z["gap_mask"].shape == (36, 48) and z["safe_point"].shape == (2,) and str(z["task"]) == "gap"
    sheet = tmp_path / "sheet.png"
    assert main(["preview", str(out), "--out", str(sheet), "--frames", "2"]) == 0
    img = cv2.imread(str(sheet))
    assert img.shape[1] == 7 * 48 + 6 * 2  # rgb depth flow normals instance | gap_mask free_mask
    gap_tile = img[18 : 18 + 36, 5 * 50 : 5 * 50 + 48]
    assert (gap_tile == 255).all(axis=-1).any()  # the gap is drawn white


@pytest.mark.parametrize("name,columns", [("forest", 6), ("dodge", 6)])
def test_preview_of_task_specs_has_mask_columns(name, columns, tmp_path):
    sheet = tmp_path / f"{name}.png"
    assert (
        main(
            [
                "preview",
                str(SPECS / f"{name}.toml"),
                "--out",
                str(sheet),
                "--frames",
                "1",
                "--set",
                "camera.resolution=[48,36]",
            ]
        )
        == 0
    )
    assert cv2.imread(str(sheet)).shape[1] == columns * 48 + (columns - 1) * 2


@pytest.mark.parametrize("name", sorted(TASKS))
def test_scenes_regenerate_bit_identically(name):
    spec = load_spec(SPECS / f"{name}.toml", ["dataset.frames=3"])
    a, b = generate_scene(spec, 1), generate_scene(spec, 1)
    for oa, ob in zip(a.objects, b.objects):
        assert np.array_equal(oa.poses, ob.poses) and np.array_equal(oa.mesh.vertices, ob.mesh.vertices)
    assert np.array_equal(a.cameras[0].poses, b.cameras[0].poses)
