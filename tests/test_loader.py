"""The PyTorch loader: random access, pairs, shard-split streaming, corruption errors, a training loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from worldgen import writer
from worldgen.data import WorldGenDataset, WorldGenStream
from worldgen.format import SHARDS_DIR, FormatError, read_exr, read_npz
from worldgen.spec import load_spec


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    from conftest import TINY

    root = tmp_path_factory.mktemp("ds")
    (root / "tiny.toml").write_text(TINY)
    spec = load_spec(root / "tiny.toml", ["dataset.scenes=4", "dataset.frames=4"])
    out = root / "out"
    writer.prepare(out, writer.dataset_metadata(spec))
    for s in range(4):
        writer.write_shard(spec, s, out)
    return out


def test_random_access_matches_files(dataset_dir):
    ds = WorldGenDataset(dataset_dir, ["rgb", "depth", "instance", "flow_fw", "flow_fw_valid"])
    assert len(ds) == 16
    s = ds[5]  # scene 1, frame 1
    assert int(s["scene"]) == 1 and int(s["frame"]) == 1
    assert s["rgb"].shape == (3, 36, 48) and s["rgb"].dtype == torch.float32
    assert s["depth"].shape == (1, 36, 48) and s["instance"].dtype == torch.int64
    assert s["flow_fw"].shape == (2, 36, 48) and s["flow_fw_valid"].dtype == torch.bool
    shard = dataset_dir / SHARDS_DIR / "000001"
    assert np.array_equal(s["depth"][0].numpy(), read_exr(shard / "000001-cam0-0001.depth.exr")["depth.Z"])
    assert np.array_equal(s["flow_fw"][1].numpy(), read_exr(shard / "000001-cam0-0001.flow_fw.exr")["flow_fw.V"])
    assert np.array_equal(s["rgb"][0].numpy(), read_exr(shard / "000001-cam0-0001.rgb.exr")["R"])
    assert np.array_equal(s["instance"][0].numpy(), read_exr(shard / "000001-cam0-0001.instance.exr")["instance.ID"])
    npz = read_npz((dataset_dir / SHARDS_DIR / "000001" / "000001-cam0-0001.npz").read_bytes())
    assert np.array_equal(s["K"].numpy(), npz["K"])
    for key in ("scene", "frame", "timestamp", "K", "camera_to_world", "world_to_camera"):  # from the manifest
        assert s[key].dtype == torch.from_numpy(np.asarray(npz[key])).dtype
        assert np.array_equal(s[key].numpy(), npz[key]), key


def test_pairs_and_relative_pose(dataset_dir):
    ds = WorldGenDataset(dataset_dir, ["depth"], pairs=True)
    assert len(ds) == 4 * 3
    p = ds[0]
    assert int(p["frame1"]["frame"]) == int(p["frame0"]["frame"]) + 1
    assert int(p["frame1"]["scene"]) == int(p["frame0"]["scene"])
    expected = torch.linalg.inv(p["frame1"]["camera_to_world"]) @ p["frame0"]["camera_to_world"]
    assert torch.allclose(p["T_1_0"], expected, atol=1e-12)


def _keys(batch_iter):
    return [(int(s), int(f)) for b in batch_iter for s, f in zip(b["scene"], b["frame"])]


def test_stream_two_workers_no_duplicates(dataset_dir):
    stream = WorldGenStream(dataset_dir, ["depth"], seed=3)
    keys = _keys(DataLoader(stream, batch_size=2, num_workers=2))
    assert sorted(keys) == [(s, f) for s in range(4) for f in range(4)]
    stream.set_epoch(1)
    again = _keys(DataLoader(stream, batch_size=2, num_workers=2))
    assert sorted(again) == sorted(keys) and again != keys  # reshuffled, still complete


def test_stream_ranks_partition(dataset_dir):
    seen = []
    for rank in range(2):
        stream = WorldGenStream(dataset_dir, ["depth"], rank=rank, world_size=2, seed=5)
        seen += _keys(DataLoader(stream, batch_size=1, num_workers=2))
    assert sorted(seen) == [(s, f) for s in range(4) for f in range(4)]


def test_corrupt_file_raises_naming_it(dataset_dir, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(dataset_dir, copy)
    victim = copy / SHARDS_DIR / "000002" / "000002-cam0-0000.depth.exr"
    data = bytearray(victim.read_bytes())
    data[-10] ^= 0x55
    victim.write_bytes(bytes(data))
    ds = WorldGenDataset(copy, ["depth"])
    ds[0]  # other shards read fine
    with pytest.raises(FormatError, match=r"000002-cam0-0000\.depth\.exr: checksum mismatch"):
        ds[8]
    (copy / SHARDS_DIR / "000003" / "000003-cam0-0001.depth.exr").unlink()
    with pytest.raises(FormatError, match=r"000003-cam0-0001\.depth\.exr: missing"):
        ds[13]
    (copy / SHARDS_DIR / "000003" / "000003-cam0-0002.npz").unlink()
    with pytest.raises(FormatError, match=r"000003-cam0-0002\.npz: missing"):
        WorldGenDataset(copy, ["depth", "flow_fw_valid"])[14]
    with pytest.raises(FormatError, match="checksum mismatch"):
        next(iter(DataLoader(WorldGenStream(copy, ["depth"], shuffle=False), num_workers=0, batch_size=16)))


def test_unknown_modality(dataset_dir):
    with pytest.raises(ValueError, match="not in this dataset"):
        WorldGenDataset(dataset_dir, ["events"])


def test_training_loop_reads_batches(dataset_dir):
    """A real (tiny) depth regression: the loss must fall over a few epochs of loader batches."""
    torch.manual_seed(0)
    ds = WorldGenDataset(dataset_dir, ["rgb", "depth"])
    loader = DataLoader(ds, batch_size=4, shuffle=True, num_workers=2, generator=torch.Generator().manual_seed(0))
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.ReLU(), torch.nn.Conv2d(8, 1, 3, padding=1))
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    losses = []
    for _ in range(6):
        total = 0.0
        for batch in loader:
            valid = torch.isfinite(batch["depth"])
            pred = net(batch["rgb"])
            loss = torch.nn.functional.l1_loss(pred[valid], batch["depth"][valid])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item()
        losses.append(total)
    assert losses[-1] < 0.5 * losses[0]
