"""Offline assets: procedural families, ShapeNetCore.v2 / Google Scanned Objects layouts, disk cache, validation."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from worldgen import assets
from worldgen.asset_library import FAMILIES, make
from worldgen.assets import AssetError, files, list_source, load_source

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """Each test gets an empty on-disk cache and an empty in-process one."""
    monkeypatch.setenv("WORLDGEN_CACHE", str(tmp_path / "cache"))
    assets.CACHE.clear()
    yield
    assets.CACHE.clear()


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_families_are_closed_normalised_and_seeded(family):
    a, b, c = load_source(f"library:{family}:3", Path("/"))
    for k, asset in enumerate((a, b, c)):
        assert (asset.name, asset.category) == (f"{family}_{k}", family)
        assert asset.mesh.is_watertight and asset.mesh.is_winding_consistent and asset.mesh.volume > 0
        assert abs(asset.mesh.extents.max() - 1.0) < 1e-9
        np.testing.assert_allclose(asset.mesh.center_mass, 0.0, atol=1e-9)
        assert asset.collision_ok and asset.base_color is not None and all(0 <= x <= 1 for x in asset.base_color)
    again = load_source(f"library:{family}:3", Path("/"))[1]
    assert again.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()  # variant k is always the same mesh
    if family != "block":  # blocks pick one of five shapes: variants may coincide
        assert not np.array_equal(a.mesh.vertices[:10], b.mesh.vertices[:10]) or len(a.mesh.vertices) != len(
            b.mesh.vertices
        )


def test_default_variant_count_and_bad_names():
    assert len(list_source("library:rock", Path("/"))) == 4
    with pytest.raises(AssetError, match="unknown library family 'dragon'"):
        list_source("library:dragon", Path("/"))
    with pytest.raises(AssetError, match="variant count must be an integer"):
        list_source("library:rock:lots", Path("/"))


def test_household_shapes_are_what_they_claim():
    """Vessels are open cavities (a point on the axis at mid height is outside the solid), bottles and cans solid."""
    for family in ("mug", "cup", "bowl"):
        mesh, _ = make(family, 1)
        top = mesh.bounds[1][2]
        assert not mesh.contains([[0.0, 0.0, 0.6 * top]])[0], family
        assert mesh.contains([[0.0, 0.0, 0.02]])[0], family  # the base is solid
    for family in ("bottle", "can"):
        mesh, _ = make(family, 1)
        assert mesh.contains([[0.0, 0.0, 0.5 * mesh.bounds[1][2]]])[0], family
    mug, _ = make("mug", 0)
    assert mug.bounds[1][0] > 1.3 * -mug.bounds[0][0]  # the handle sticks out on +x
    rock, _ = make("rock", 0)
    r = np.linalg.norm(rock.vertices - rock.center_mass, axis=1)
    assert r.std() / r.mean() > 0.05  # noisy, not a sphere


def test_shapenet_layout(recwarn):
    refs = list_source(f"shapenet:{DATA / 'shapenet'}", Path("/"))
    assert [(r.name, r.category) for r in refs] == [
        ("02942699_9c0d1e2f", "02942699"),  # no taxonomy entry: the synset id
        ("mug_1a2b3c4d", "mug"),
        ("mug_5e6f7a8b", "mug"),
    ]
    assert [r.name for r in list_source(f"shapenet:{DATA / 'shapenet' / '03797390'}", Path("/"))] == [
        "mug_1a2b3c4d",
        "mug_5e6f7a8b",
    ]
    (one,) = list_source(f"shapenet:{DATA / 'shapenet' / '03797390' / '1a2b3c4d'}", Path("/"))
    asset = one.load()
    # the file's box is 0.3 x 0.5 (y, up) x 0.3: turned z-up and scaled to a 1 m longest side
    np.testing.assert_allclose(asset.mesh.extents, [0.6, 0.6, 1.0], atol=1e-6)
    np.testing.assert_allclose(asset.base_color, (0.6, 0.3, 0.2))
    with pytest.raises(AssetError, match="no ShapeNetCore.v2 models"):
        list_source(f"shapenet:{DATA / 'gso'}", Path("/"))
    with pytest.raises(AssetError, match="no such directory"):
        list_source("shapenet:/nonexistent/ShapeNetCore.v2", Path("/"))


def test_gso_layout_finds_textures_and_categories():
    refs = list_source(f"gso:{DATA / 'gso'}", Path("/"))
    assert [(r.name, r.category) for r in refs] == [("Small_Block", "Small_Block"), ("Tiny_Cup", "Cup")]
    cup = refs[1].load()
    assert cup.texture == str((DATA / "gso" / "Tiny_Cup" / "materials" / "textures" / "texture.png").resolve())
    assert cup.mesh.visual.uv is not None and len(cup.mesh.visual.uv) == len(cup.mesh.vertices)
    assert abs(cup.mesh.extents.max() - 1.0) < 1e-9  # GSO is metres, z-up: only scaled
    np.testing.assert_allclose(cup.mesh.extents[:2] / cup.mesh.extents[2], 0.8, atol=0.02)
    (block,) = list_source(f"gso:{DATA / 'gso' / 'Small_Block'}", Path("/"))
    assert block.load().texture is not None


def test_disk_cache_is_used_after_first_processing(tmp_path, monkeypatch):
    src = f"gso:{DATA / 'gso' / 'Tiny_Cup'}"
    first = load_source(src, Path("/"))[0]
    entries = list((tmp_path / "cache" / "assets").glob("*.npz"))
    assert len(entries) == 1
    assets.CACHE.clear()  # a new process, as far as the cache can tell

    def no_processing(*args):
        raise AssertionError("parsed again despite the disk cache")

    original = files._process
    monkeypatch.setattr(files, "_process", no_processing)
    second = load_source(src, Path("/"))[0]
    for key in ("vertices", "faces", "vertex_normals"):
        assert getattr(first.mesh, key).tobytes() == getattr(second.mesh, key).tobytes()
    np.testing.assert_array_equal(first.mesh.visual.uv, second.mesh.visual.uv)
    assert (first.texture, first.smooth, first.collision_ok) == (second.texture, second.smooth, second.collision_ok)
    entries[0].write_bytes(b"not an npz")  # a damaged entry is a miss, not an error
    assets.CACHE.clear()
    monkeypatch.setattr(files, "_process", original)
    third = load_source(src, Path("/"))[0]
    assert third.mesh.vertices.tobytes() == first.mesh.vertices.tobytes()


@pytest.mark.filterwarnings("ignore:.*not watertight")
def test_invalid_meshes_warn_and_fall_back_to_the_hull(tmp_path):
    from worldgen.generators.simulation import collision_for
    from worldgen.spec import PhysicsSpec

    a = trimesh.creation.box()
    b = trimesh.creation.box()
    b.apply_translation([1.0, 1.0, 0.0])  # touches a along one edge: four faces there, non-manifold
    trimesh.util.concatenate([a, b]).export(tmp_path / "bowtie.ply")
    with pytest.warns(
        UserWarning, match=r"bowtie.ply: not a closed 2-manifold \(.*non-manifold edges.*\); .*convex hull"
    ):
        (asset,) = load_source("bowtie.ply", tmp_path)
    assert not asset.collision_ok
    phys = PhysicsSpec(collision="convex_decomposition")
    assert collision_for(phys, asset.category, asset.collision_ok) == "convex_hull"
    assert collision_for(phys, "rock", True) == "convex_decomposition"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a closed library mesh gives no warning
        load_source("library:mug:1", Path("/"))


def test_pile_uses_library_and_dataset_sources(tmp_path):
    from worldgen.generators import class_names, generate_scene
    from worldgen.spec import load_spec

    spec = tmp_path / "s.toml"
    spec.write_text(f"""
[dataset]
name = "lib"
seed = 1
scenes = 1
frames = 2

[generator]
kind = "pile"

[generator.pile]
count = 5
assets = ["library:rock:2", "library:mug:2", "shapenet:{DATA / "shapenet"}", "gso:{DATA / "gso"}"]
size = 0.2

[camera]
resolution = [16, 12]
""")
    s = load_spec(spec)
    names = class_names(s)
    assert {"rock", "mug", "02942699", "Cup", "Small_Block"} <= set(names)
    scene = generate_scene(s, 0)
    assert len([o for o in scene.objects if o.dynamic]) == 5


def test_one_in_process_cache_holds_every_kind_and_hands_out_copies(tmp_path):
    cube = load_source("primitive:cube", Path("/"))[0]
    mug = load_source("library:mug:1", Path("/"))[0]
    cup = load_source(f"gso:{DATA / 'gso' / 'Tiny_Cup'}", Path("/"))[0]
    kinds = sorted(key[0] for key in assets.CACHE._entries)
    assert kinds == ["file", "library", "primitive"]
    for asset, source in ((cube, "primitive:cube"), (mug, "library:mug:1"), (cup, f"gso:{DATA / 'gso' / 'Tiny_Cup'}")):
        asset.mesh.vertices[:] = 0.0  # a caller scribbling on its copy ...
        again = load_source(source, Path("/"))[0]
        assert np.abs(again.mesh.vertices).max() > 0.1  # ... never reaches the cache
    small = assets.AssetCache(size=2)
    for k in range(3):
        small.get(("k", k), lambda: (load_source("primitive:cube", Path("/"))[0], []))
    assert len(small) == 2 and ("k", 0) not in small._entries  # least recently used out first


def test_a_changed_mesh_file_is_read_again(tmp_path):
    path = tmp_path / "thing.obj"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(path)
    first = load_source(str(path), Path("/"))[0]
    trimesh.creation.box(extents=(1.0, 0.5, 0.25)).export(path)
    os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 10**9))
    second = load_source(str(path), Path("/"))[0]
    np.testing.assert_allclose(first.mesh.extents, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(second.mesh.extents, [1.0, 0.5, 0.25])
