"""worldgen preview: pick scene, camera and frames; sensor outputs (ToF zones, events, disparity) in the sheet."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from worldgen.cli.main import main
from worldgen.preview import COLUMNS, event_frame_to_display, parse_frames, sheet_columns, tof_overlay

SPECS = Path(__file__).resolve().parents[1] / "scenespecs"


def test_frames_option():
    assert parse_frames("3", 10) == [0, 1, 2]
    assert parse_frames("8", 4) == [0, 1, 2, 3]  # the first N, as many as there are
    assert parse_frames("2:5", 10) == [2, 3, 4]
    assert parse_frames("0,4,9", 10) == [0, 4, 9]
    for bad in ("0", "x", "3:2", "12:13", "1,12"):
        with pytest.raises(ValueError, match="--frames"):
            parse_frames(bad, 10)


def test_tof_zones_are_drawn_over_the_image_coloured_by_status():
    image = np.zeros((40, 40, 3), np.uint8)
    zones = np.array([[[0, 0, 20, 20], [20, 0, 40, 20]], [[0, 20, 20, 40], [20, 20, 40, 40]]], dtype=np.float64)
    depth = np.array([[1.0, 2.0], [0.0, 3.0]], np.float32)
    status = np.array([[5, 5], [255, 5]], np.uint8)
    out = tof_overlay(image, zones, depth, status)
    assert (out[0, 5] > 0).any() and (out[5, 0] > 0).any()  # the first zone's box edges
    assert (out[10, 10] == 0).all()  # inside a box the image shows through
    assert tuple(out[30, 0]) == (128, 128, 128)  # an invalid zone is grey
    assert tuple(out[0, 5]) != tuple(out[0, 25])  # valid zones coloured by depth


def test_event_frames_show_on_red_and_off_blue():
    counts = np.zeros((4, 4, 2), np.uint32)
    counts[0, 0, 0], counts[1, 1, 1] = 3, 3
    img = event_frame_to_display(counts)
    assert img[0, 0, 0] == 255 and img[0, 0, 2] == 0 and img[1, 1, 2] == 255 and img[1, 1, 0] == 0
    assert (img[2, 2] == 0).all()


def test_sheet_columns_follow_the_sensors():
    assert sheet_columns([{"rgb": 0}]) == COLUMNS
    assert sheet_columns([{"rgb": 0, "tof_zones": 0, "tof_depth": 0, "disparity": 0}]) == (*COLUMNS, "tof", "disparity")


def test_preview_of_a_spec_picks_scene_camera_frames_and_shows_the_tof(tmp_path, capsys):
    sheet = tmp_path / "s.png"
    assert (
        main(
            [
                "preview",
                str(SPECS / "sensors.toml"),
                "--out",
                str(sheet),
                "--scene",
                "1",
                "--camera",
                "wide",
                "--frames",
                "0,2",
                "--set",
                "camera.resolution=[64,48]",
            ]
        )
        == 0
    )
    assert "scene 1 wide frame 0" in capsys.readouterr().out
    img = cv2.imread(str(sheet))
    assert img.shape == (18 + 2 * 48 + 2, 6 * 64 + 5 * 2, 3)  # 2 rows; rgb .. instance + tof
    assert main(["preview", str(SPECS / "sensors.toml"), "--out", str(sheet), "--camera", "nope"]) == 1
    assert "--camera: no camera 'nope'" in capsys.readouterr().err


def test_preview_of_a_dataset_picks_a_scene_and_frames(tiny_spec_path, tmp_path, capsys):
    ds = tmp_path / "ds"
    assert (
        main(
            ["render", str(tiny_spec_path), "--out", str(ds), "--workers", "1", "--quiet", "--set", "dataset.scenes=2"]
        )
        == 0
    )
    sheet = tmp_path / "d.png"
    assert main(["preview", str(ds), "--out", str(sheet), "--scene", "1", "--frames", "1:3"]) == 0
    assert "scene 1 cam0 frame 1" in capsys.readouterr().out
    assert cv2.imread(str(sheet)).shape[0] == 18 + 2 * 36 + 2
    assert main(["preview", str(ds), "--out", str(sheet), "--scene", "7"]) == 1
    assert "--scene: scene 7 is not in a finished shard" in capsys.readouterr().err
