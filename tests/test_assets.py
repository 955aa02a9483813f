"""Asset sources: normalisation, .obj/.mtl materials, asset lists, clear one-line errors."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from worldgen.assets import PRIMITIVES, PYVISTA_MESHES, AssetError, load_source, normalise

CUBE_OBJ = """mtllib {mtl}
o cube
v -1 -1 -1
v 1 -1 -1
v 1 1 -1
v -1 1 -1
v -1 -1 1
v 1 -1 1
v 1 1 1
v -1 1 1
usemtl red
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
"""


def write_cube(directory: Path, stem="mug", kd="0.8 0.1 0.1", mtl_name=None, texture=None) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    mtl_name = mtl_name or f"{stem}.mtl"
    (directory / f"{stem}.obj").write_text(CUBE_OBJ.format(mtl=mtl_name))
    lines = ["newmtl red", f"Kd {kd}"] + ([f"map_Kd {texture}"] if texture else [])
    (directory / mtl_name).write_text("\n".join(lines) + "\n")
    return directory / f"{stem}.obj"


def centre_of_mass(mesh):
    return mesh.center_mass if mesh.is_watertight else mesh.convex_hull.center_mass


@pytest.mark.parametrize("source", [f"primitive:{n}" for n in PRIMITIVES] + [f"pyvista:{n}" for n in PYVISTA_MESHES])
def test_sources_load_normalised(source):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the airplane is not watertight
        (asset,) = load_source(source, Path("."))
    name = source.split(":")[1]
    assert asset.name == asset.category == name
    assert abs(asset.mesh.extents.max() - 1.0) < 1e-9
    np.testing.assert_allclose(centre_of_mass(asset.mesh), 0.0, atol=1e-6)
    assert asset.base_color is None and asset.texture is None
    if source.startswith("primitive:"):
        assert asset.smooth == (name != "cube")
        assert asset.mesh.is_watertight


def test_normalise_size_and_copy():
    box = trimesh.creation.box(extents=(2.0, 4.0, 1.0))
    box.apply_translation([5.0, -3.0, 1.0])
    out = normalise(box, 0.3)
    assert abs(out.extents.max() - 0.3) < 1e-9
    np.testing.assert_allclose(out.center_mass, 0.0, atol=1e-9)
    np.testing.assert_allclose(out.extents, [0.15, 0.3, 0.075])
    assert box.extents.max() == 4.0  # input untouched


def test_cached_loads_are_independent_copies():
    a = load_source("primitive:cube", Path("."))[0]
    a.mesh.apply_scale(10.0)
    b = load_source("primitive:cube", Path("."))[0]
    assert abs(b.mesh.extents.max() - 1.0) < 1e-12


def test_non_watertight_warns_once_per_asset(tmp_path):
    sheet = trimesh.creation.box().slice_plane([0, 0, 0.4], [0, 0, -1])  # open box: no lid
    sheet.export(tmp_path / "tray.ply")
    with pytest.warns(UserWarning, match="not watertight") as record:
        load_source("tray.ply", tmp_path)
        load_source("tray.ply", tmp_path)  # cached: no second warning
    assert len([w for w in record if "not watertight" in str(w.message)]) == 1


def test_degenerate_meshes_rejected():
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [[0, 1, 2], [1, 3, 2]])
    with pytest.raises(AssetError, match="degenerate"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        normalise(flat, 1.0, "flat")
    nan = trimesh.creation.box()
    nan.vertices[0, 0] = np.nan
    with pytest.raises(AssetError, match="non-finite"):
        normalise(nan, 1.0)


def test_list_file_obj_with_mtl(tmp_path):
    write_cube(tmp_path / "models", "mug")
    write_cube(tmp_path / "models", "box", kd="0.1 0.2 0.9", mtl_name="other.mtl", texture="wood.png")
    (tmp_path / "models" / "wood.png").write_bytes(b"")
    (tmp_path / "assets.txt").write_text("# my assets\n\nmodels/mug.obj models/mug.mtl\nmodels/box.obj  # own mtllib\n")
    mug, box = load_source("list:assets.txt", tmp_path)
    assert (mug.name, mug.category) == ("mug", "mug")
    np.testing.assert_allclose(mug.base_color, (0.8, 0.1, 0.1))
    assert mug.texture is None and not mug.smooth
    np.testing.assert_allclose(box.base_color, (0.1, 0.2, 0.9))
    assert box.texture == str((tmp_path / "models" / "wood.png").resolve())
    assert abs(mug.mesh.extents.max() - 1.0) < 1e-9
    np.testing.assert_allclose(mug.mesh.center_mass, 0.0, atol=1e-9)


def test_list_file_missing_entry_names_line(tmp_path):
    write_cube(tmp_path, "mug")
    (tmp_path / "assets.txt").write_text("mug.obj\n# comment\nmodels/missing.obj\n")
    with pytest.raises(AssetError) as err:
        load_source("list:assets.txt", tmp_path)
    assert str(err.value) == "assets.txt:3: no such file: models/missing.obj"
    (tmp_path / "assets.txt").write_text("mug.obj nope.mtl\n")
    with pytest.raises(AssetError, match=r"^assets.txt:1: no such file: nope.mtl$"):
        load_source("list:assets.txt", tmp_path)


def test_plain_path_and_bad_files(tmp_path):
    write_cube(tmp_path, "mug")
    (asset,) = load_source("mug.obj", tmp_path)
    np.testing.assert_allclose(asset.base_color, (0.8, 0.1, 0.1))
    (tmp_path / "empty.obj").write_text("")
    with pytest.raises(AssetError, match=r"^empty.obj: empty mesh"):
        load_source("empty.obj", tmp_path)
    (tmp_path / "junk.stl").write_bytes(b"\x00\x01garbage")
    with pytest.raises(AssetError, match=r"^junk.stl: "):
        load_source("junk.stl", tmp_path)
    (tmp_path / "a.fbx").write_text("x")
    with pytest.raises(AssetError, match="unsupported mesh format"):
        load_source("a.fbx", tmp_path)
    with pytest.raises(AssetError, match=r"^no such file: nope.obj$"):
        load_source("nope.obj", tmp_path)


def test_file_cache_follows_mtime(tmp_path):
    write_cube(tmp_path, "mug")
    assert load_source("mug.obj", tmp_path)[0].base_color == pytest.approx((0.8, 0.1, 0.1))
    mtl = tmp_path / "mug.mtl"
    mtl.write_text("newmtl red\nKd 0.0 1.0 0.0\n")
    st = mtl.stat()
    os.utime(mtl, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # mtime granularity may be coarse
    assert load_source("mug.obj", tmp_path)[0].base_color == pytest.approx((0.0, 1.0, 0.0))


@pytest.mark.parametrize(
    "source, message",
    [
        ("primitive:cub", "unknown primitive 'cub' (expected one of: cube, sphere, cylinder, cone, capsule, torus)"),
        ("pyvista:cow", "unknown pyvista mesh 'cow' (expected one of: airplane, ant, nut)"),
        ("blender:cube", "unknown asset source prefix 'blender'"),
    ],
)
def test_unknown_sources(source, message):
    with pytest.raises(AssetError) as err:
        load_source(source, Path("."))
    assert message in str(err.value) and "\n" not in str(err.value)
