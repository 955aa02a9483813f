"""worldgen view: an off-screen PNG of a spec's or a dataset's scene, with a frustum per camera and frame."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

pytest.importorskip("pyvista")

from worldgen.cli.main import main  # noqa: E402
from worldgen.view import FRUSTUM_FRAMES, frustum_frames, view  # noqa: E402

SPECS = Path(__file__).resolve().parents[1] / "scenespecs"


def test_view_of_a_rig_spec_draws_every_camera_and_tof_along_the_trajectory(tmp_path):
    out = tmp_path / "view.png"
    summary = view(SPECS / "rig.toml", out=out, overrides=["dataset.frames=3"], window_size=(320, 240))
    # rig.toml: a stereo pair + back, left, right = 5 cameras, 4 of them carry an L5
    assert summary.frustums == 5 * 3 and summary.tof_frustums == 4 * 3
    assert summary.paths >= 1 and summary.footprints == 0  # the rig's pile is still falling; not a city
    img = cv2.imread(str(out))
    assert img is not None and img.shape == (240, 320, 3) and img.std() > 10  # a picture, not a blank


def test_view_of_a_dataset_regenerates_its_scene(tiny_spec_path, tmp_path, capsys):
    ds = tmp_path / "ds"
    assert (
        main(
            ["render", str(tiny_spec_path), "--out", str(ds), "--workers", "1", "--quiet", "--set", "dataset.scenes=1"]
        )
        == 0
    )
    png = tmp_path / "v.png"
    assert main(["view", str(ds), "--out", str(png)]) == 0
    assert "3 camera frustums" in capsys.readouterr().out  # one camera, 3 frames
    assert png.stat().st_size > 1000
    assert main(["view", str(ds), "--out", str(png), "--scene", "5"]) == 1
    assert "--scene: 5 out of range" in capsys.readouterr().err


def test_long_trajectories_are_subsampled():
    assert frustum_frames(4) == [0, 1, 2, 3]
    many = frustum_frames(100)
    assert len(many) == FRUSTUM_FRAMES and many[0] == 0 and many[-1] == 99


def test_no_display_and_no_trame_are_one_line_errors(tiny_spec_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(tiny_spec_path)]) == 1
    assert "no display for an interactive window: pass --out" in capsys.readouterr().err
    try:
        import trame  # noqa: F401
    except ImportError:
        assert main(["view", str(tiny_spec_path), "--html", "v.html"]) == 1
        assert "trame" in capsys.readouterr().err
