"""Shard writing: determinism, atomic publication, checksums, format round trip."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import tree_bytes

from worldgen import pipeline, writer
from worldgen.format import MANIFEST_FILE, SHARDS_DIR, read_exr, read_npz, shard_name, verify_shard, write_frame
from worldgen.generators import generate_scene
from worldgen.spec import load_spec


def render_all(spec, out):
    writer.prepare(out, writer.dataset_metadata(spec))
    for s in range(writer.shard_count(spec)):
        writer.write_shard(spec, s, out)


def test_two_runs_identical_bytes(tiny_spec_path, tmp_path):
    spec = load_spec(tiny_spec_path)
    render_all(spec, tmp_path / "a")
    render_all(spec, tmp_path / "b")
    a, b = tree_bytes(tmp_path / "a"), tree_bytes(tmp_path / "b")
    assert a.keys() == b.keys() and len(a) == 1 + 3 * (1 + 3 * 8)  # dataset.json; manifest + 3 x (npz + 7 exr)
    assert a == b


def test_scene_regenerates_alone_in_any_order(tiny_spec_path):
    spec = load_spec(tiny_spec_path)
    forward = [generate_scene(spec, i) for i in range(3)]
    alone = generate_scene(spec, 2)
    for x, y in zip(forward[2].objects, alone.objects):
        assert np.array_equal(x.poses, y.poses) and np.array_equal(x.mesh.vertices, y.mesh.vertices)
    assert np.array_equal(forward[2].cameras[0].poses, alone.cameras[0].poses)
    assert not np.array_equal(forward[0].cameras[0].poses, forward[1].cameras[0].poses)


def test_camera_change_keeps_layout(tiny_spec_path):
    a = generate_scene(load_spec(tiny_spec_path), 1)
    b = generate_scene(load_spec(tiny_spec_path, ["camera.orbit.radius=3.0"]), 1)
    assert all(np.array_equal(x.poses, y.poses) for x, y in zip(a.objects, b.objects))
    assert not np.array_equal(a.cameras[0].poses, b.cameras[0].poses)


def test_objects_move_under_physics(tiny_spec_path):
    scene = generate_scene(load_spec(tiny_spec_path), 0)
    dynamic = [o for o in scene.objects if o.dynamic]
    assert dynamic and all(o.poses[-1, 2, 3] < o.poses[0, 2, 3] for o in dynamic)  # falling
    ground = scene.objects[0]
    assert ground.name == "ground" and np.array_equal(ground.poses[0], ground.poses[-1])


def test_verify_detects_corruption(tiny_spec_path, tmp_path):
    spec = load_spec(tiny_spec_path)
    render_all(spec, tmp_path)
    shard = tmp_path / SHARDS_DIR / shard_name(1)
    assert verify_shard(shard) == []
    exr = sorted(shard.glob("*.exr"))[0]
    data = bytearray(exr.read_bytes())
    data[len(data) // 2] ^= 0xFF
    exr.write_bytes(bytes(data))
    npz = sorted(shard.glob("*.npz"))[1]
    npz.unlink()
    (shard / "stray.txt").write_text("x")
    problems = verify_shard(shard)
    assert f"{exr}: checksum mismatch" in problems
    assert f"{npz}: missing" in problems
    assert f"{shard / 'stray.txt'}: not in the manifest" in problems


def test_failed_shard_leaves_nothing(tiny_spec_path, tmp_path, monkeypatch):
    spec = load_spec(tiny_spec_path)
    writer.prepare(tmp_path, writer.dataset_metadata(spec))

    def boom(spec, index):
        raise RuntimeError("generator exploded")

    monkeypatch.setattr(pipeline, "generate_scene", boom)
    with pytest.raises(RuntimeError, match="exploded"):
        writer.write_shard(spec, 0, tmp_path)
    assert list((tmp_path / SHARDS_DIR).iterdir()) == []
    assert writer.pending_shards(tmp_path, spec) == [0, 1, 2]


def test_unfinished_shard_does_not_exist(tiny_spec_path, tmp_path):
    spec = load_spec(tiny_spec_path)
    render_all(spec, tmp_path)
    (tmp_path / SHARDS_DIR / shard_name(2) / MANIFEST_FILE).unlink()
    assert writer.pending_shards(tmp_path, spec) == [2]
    writer.prepare(tmp_path, writer.dataset_metadata(spec))
    writer.write_shard(spec, 2, tmp_path)  # the rerun redoes it
    assert writer.pending_shards(tmp_path, spec) == []


def test_other_spec_refused(tiny_spec_path, tmp_path):
    spec = load_spec(tiny_spec_path)
    writer.prepare(tmp_path, writer.dataset_metadata(spec))
    other = load_spec(tiny_spec_path, ["dataset.seed=12"])
    with pytest.raises(FileExistsError, match="holds a dataset of another spec"):
        writer.check_target(tmp_path, writer.dataset_metadata(other))


def test_frame_round_trip_is_lossless(tmp_path):
    rng = np.random.default_rng(0)
    arrays = {
        "rgb": rng.random((5, 7, 3), dtype=np.float32),
        "depth": np.where(rng.random((5, 7)) > 0.5, np.inf, 3.25).astype(np.float32),
        "instance": np.array([[0, 1, 255, 256, 65536, 2**31, 2**32 - 1]] * 5, dtype=np.uint32),
        "flow_fw": rng.normal(size=(5, 7, 2)).astype(np.float32),
        "flow_fw_valid": rng.random((5, 7)) > 0.5,
    }
    names = write_frame(tmp_path, "s", arrays, {"frame": np.int64(3)})
    assert names == ["s.npz", "s.depth.exr", "s.flow_fw.exr", "s.instance.exr", "s.rgb.exr"]
    rgb, depth = read_exr(tmp_path / "s.rgb.exr"), read_exr(tmp_path / "s.depth.exr")
    ids, flow = read_exr(tmp_path / "s.instance.exr"), read_exr(tmp_path / "s.flow_fw.exr")
    assert set(rgb) == {"R", "G", "B"} and set(depth) == {"depth.Z"} and set(flow) == {"flow_fw.U", "flow_fw.V"}
    assert ids["instance.ID"].dtype == np.uint32 and np.array_equal(ids["instance.ID"], arrays["instance"])
    assert np.array_equal(depth["depth.Z"], arrays["depth"])
    assert np.array_equal(np.stack([rgb["R"], rgb["G"], rgb["B"]], -1), arrays["rgb"])
    npz = read_npz((tmp_path / "s.npz").read_bytes())
    assert np.array_equal(npz["flow_fw_valid"], arrays["flow_fw_valid"]) and npz["frame"] == 3


def test_resume_opens_only_the_shards_that_exist(tiny_spec_path, tmp_path, monkeypatch):
    """Which shards are left is one listing of shards/ plus a manifest read per existing folder, not a look for
    each of a million shards (on an object store, a request each)."""
    spec = load_spec(tiny_spec_path, ["dataset.scenes=100000"])
    writer.prepare(tmp_path, writer.dataset_metadata(spec))
    writer.write_shard(spec, 7, tmp_path)
    opened = []
    real = writer.load_manifest
    monkeypatch.setattr(writer, "load_manifest", lambda folder: opened.append(folder.name) or real(folder))
    pending = writer.pending_shards(tmp_path, spec)
    assert len(pending) == 99999 and 7 not in pending
    assert opened == [shard_name(7)]
