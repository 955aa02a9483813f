"""The worldgen command as a user meets it: validate, schema, render, inspect, preview, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
from conftest import SPECS

from worldgen.cli.main import main
from worldgen.format import SHARDS_DIR


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "worldgen.cli.main", *map(str, args)], capture_output=True, text=True, timeout=300
    )


def test_validate_ok(capsys):
    assert main(["validate", str(SPECS / "pile.toml")]) == 0
    assert "ok (pile: 4 scenes x 6 frames" in capsys.readouterr().out


def test_bad_spec_one_line_exit_1_nothing_written(tmp_path):
    out = tmp_path / "never"
    r = run("render", SPECS / "pile.toml", "--out", out, "--set", "camera.resolution=[64,-1]")
    assert r.returncode == 1
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("worldgen: error: ")
    assert "camera: resolution must be" in r.stderr
    assert not out.exists()


def test_schema_is_json(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["title"] == "WorldGen scene spec"


def test_render_inspect_verify_preview(tiny_spec_path, tmp_path, capsys):
    out = tmp_path / "ds"
    assert (
        main(
            ["render", str(tiny_spec_path), "--out", str(out), "--workers", "1", "--quiet", "--set", "dataset.scenes=2"]
        )
        == 0
    )
    assert main(["inspect", str(out), "--verify"]) == 0
    text = capsys.readouterr().out
    assert "shards: 2/2 finished, 6 samples" in text and "2 shards checked, 0 bad files" in text
    victim = out / SHARDS_DIR / "000001" / "000001-cam0-0002.npz"
    victim.write_bytes(victim.read_bytes()[:-3])
    assert main(["inspect", str(out), "--verify"]) == 1
    assert f"bad file: {victim}: checksum mismatch" in capsys.readouterr().err

    sheet = tmp_path / "sheet.png"
    assert main(["preview", str(out), "--out", str(sheet), "--frames", "2"]) == 0
    img = cv2.imread(str(sheet))
    assert img.shape[0] > 2 * 36 and img.shape[1] == 5 * 48 + 4 * 2


def test_preview_of_spec(tiny_spec_path, tmp_path):
    sheet = tmp_path / "s.png"
    assert main(["preview", str(tiny_spec_path), "--out", str(sheet), "--frames", "3"]) == 0
    img = cv2.imread(str(sheet))
    assert img is not None and img.std() > 5  # not a blank picture


def test_inspect_not_a_dataset(tmp_path, capsys):
    assert main(["inspect", str(tmp_path)]) == 1
    assert "dataset.json: no such file" in capsys.readouterr().err


def test_render_into_other_dataset_refused(tiny_spec_path, tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["render", str(tiny_spec_path), "--out", str(out), "--quiet", "--set", "dataset.scenes=1"]) == 0
    before = sorted(p.name for p in out.rglob("*"))
    assert main(["render", str(tiny_spec_path), "--out", str(out), "--quiet", "--set", "dataset.seed=5"]) == 1
    assert "holds a dataset of another spec" in capsys.readouterr().err
    assert sorted(p.name for p in out.rglob("*")) == before


@pytest.mark.parametrize("spec", sorted(SPECS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_specs_render(spec, tmp_path, capsys):
    """Every shipped spec validates and renders (shrunk to a thumbnail) into a verified dataset."""
    out = tmp_path / "out"
    assert main(["validate", str(spec)]) == 0
    assert (
        main(
            [
                "render",
                str(spec),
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
                "camera.resolution=[32,24]",
            ]
        )
        == 0
    )
    assert main(["inspect", str(out), "--verify"]) == 0
    check_other_readers(out, tmp_path)


def check_other_readers(root, tmp_path):
    """Issue 21: each camera's rgb opens in OpenCV and Blender as the picture; ids read back exactly with OpenEXR."""

    import numpy as np

    from worldgen.data import WorldGenDataset
    from worldgen.format import MODALITIES, SHARDS_DIR, exr_name, load_dataset_json, read_exr

    meta = load_dataset_json(root)
    pictures, ours = [], []
    for cam in meta["cameras"]:
        held = [m["name"] for m in cam["modalities"]]
        ids = [m for m in held if MODALITIES[m].file == "exr" and MODALITIES[m].dtype == "uint32"]
        sample = WorldGenDataset(root, ["rgb", *ids], cameras=[cam["name"]])[0]
        stem = f"000000-{cam['name']}-0000"
        for m in ids:  # every id channel, exactly
            channels = read_exr(root / SHARDS_DIR / "000000" / exr_name(stem, m))
            for k, c in enumerate(MODALITIES[m].exr_channels()):
                assert channels[c].dtype == np.uint32 and np.array_equal(channels[c], sample[m][k].numpy()), c
        pictures.append(str(root / SHARDS_DIR / "000000" / exr_name(stem, "rgb")))
        ours.append(sample["rgb"].numpy().transpose(1, 2, 0))
    out = tmp_path / "other_readers.npz"
    subprocess.run(
        [sys.executable, str(Path(__file__).with_name("other_readers.py")), str(out), *pictures],
        check=True,
        capture_output=True,
    )
    read = np.load(out)
    for k, rgb in enumerate(ours):
        h, w = rgb.shape[:2]
        assert f"cv2_{k}" in read, f"OpenCV cannot open {pictures[k]}"
        assert np.array_equal(read[f"cv2_{k}"][..., ::-1], rgb)  # BGR, float32, bit-exact
        assert tuple(read[f"bpy_size_{k}"]) == (w, h), f"Blender opens {pictures[k]} as {read[f'bpy_size_{k}']}"
        pixels = read[f"bpy_pixels_{k}"].reshape(h, w, 4)[::-1]  # Blender: bottom row first, RGBA
        assert np.allclose(pixels[..., :3], rgb, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    "spec", sorted(p for p in SPECS.glob("*.toml") if p.name != "pile_cycles.toml"), ids=lambda p: p.name
)
def test_shipped_specs_render_with_cycles(spec, tmp_path):
    """The photoreal renderer takes every generator's scenes too (1 sample, thumbnail size)."""
    out = tmp_path / "out"
    assert (
        main(
            [
                "render",
                str(spec),
                "--out",
                str(out),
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
                "dataset.frames=2",
                "--set",
                "camera.resolution=[32,24]",
            ]
        )
        == 0
    )
    assert main(["inspect", str(out), "--verify"]) == 0
