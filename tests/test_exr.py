"""EXR I/O: every codec round-trips exactly; the in-place view of uncompressed files equals OpenEXR's decode."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from worldgen import exr, writer
from worldgen.data import WorldGenDataset
from worldgen.exr import COMPRESSIONS, read_channels, read_exr, uncompressed_view, write_exr
from worldgen.format import MODALITIES, exr_planes
from worldgen.spec import load_spec

RNG = np.random.default_rng(0)
PLANES = {
    "float32": {
        "B": RNG.random((5, 7), np.float32),
        "G": np.full((5, 7), np.inf, np.float32),
        "R": RNG.normal(size=(5, 7)).astype(np.float32),
    },
    "float16": {"normals.X": RNG.random((5, 7)).astype(np.float16), "normals.Y": np.zeros((5, 7), np.float16)},
    "uint32": {"instance.ID": np.array([[0, 1, 255, 256, 65536, 2**31, 2**32 - 1]] * 5, np.uint32)},
}


@pytest.mark.parametrize("codec", sorted(COMPRESSIONS))
@pytest.mark.parametrize("kind", sorted(PLANES))
def test_every_codec_round_trips_exactly(codec, kind, tmp_path):
    path = tmp_path / "x.exr"
    write_exr(path, PLANES[kind], codec)
    data = np.fromfile(path, np.uint8)
    assert (uncompressed_view(data) is not None) == (codec == "none")  # the fast path is taken exactly there
    decoded, reference = read_channels(path, data), read_exr(path)
    assert decoded.keys() == reference.keys() == PLANES[kind].keys()
    for name, plane in PLANES[kind].items():
        assert decoded[name].dtype == reference[name].dtype == plane.dtype
        assert np.array_equal(decoded[name], plane) and np.array_equal(reference[name], plane)


@pytest.mark.parametrize("half", [False, True])
@pytest.mark.parametrize("name", sorted(m for m in MODALITIES if MODALITIES[m].file == "exr"))
def test_uncompressed_files_are_openexrs_own_bytes(name, half, tmp_path):
    """The NumPy-assembled uncompressed file equals, byte for byte, what OpenEXR writes for every modality."""
    mod = MODALITIES[name]
    shape = (23, 37) + ((len(mod.exr_channels()),) if len(mod.exr_channels()) > 1 else ())
    values = RNG.normal(size=shape) * 1e3 if np.dtype(mod.dtype).kind == "f" else RNG.integers(0, 2**32, shape)
    planes = exr_planes(name, values, half=half)
    assert exr.uncompressed_bytes(planes) is not None  # the assembled path is the one taken
    write_exr(tmp_path / "numpy.exr", planes, "none")
    exr._openexr_write(tmp_path / "openexr.exr", planes, "none")
    assert (tmp_path / "numpy.exr").read_bytes() == (tmp_path / "openexr.exr").read_bytes()


def test_mixed_pixel_types_are_left_to_openexr(tmp_path):
    mixed = {"A": np.ones((3, 4), np.float32), "B": np.ones((3, 4), np.uint32)}
    assert exr.uncompressed_bytes(mixed) is None
    write_exr(tmp_path / "m.exr", mixed, "none")
    decoded = read_exr(tmp_path / "m.exr")
    assert decoded["A"].dtype == np.float32 and decoded["B"].dtype == np.uint32


def test_view_refuses_anything_unexpected(tmp_path):
    path = tmp_path / "x.exr"
    write_exr(path, PLANES["float32"], "none")
    data = np.fromfile(path, np.uint8)
    assert uncompressed_view(data) is not None
    rows = 5 * (8 + 3 * 7 * 4)
    for cut in (data[:-1], data[:-rows], np.concatenate([data, np.zeros(4, np.uint8)])):
        assert uncompressed_view(cut) is None  # truncated or padded: OpenEXR decides
    bad = data.copy()
    bad[len(data) - rows] ^= 1  # the first chunk's y
    assert uncompressed_view(bad) is None
    assert uncompressed_view(np.frombuffer(b"not an exr at all", np.uint8)) is None


def test_loader_reads_every_codec_and_half_floats(tiny_spec_path, tmp_path):
    """Depth (float), ids (uint) and masks are identical across codecs; half rgb/normals are within 2^-11."""
    reads = {}
    for codec, half in (("none", False), ("zip", False), ("piz", True)):
        spec = load_spec(
            tiny_spec_path,
            [
                "dataset.scenes=1",
                "dataset.frames=2",
                f'outputs.compression="{codec}"',
                f"outputs.half_float={str(half).lower()}",
            ],
        )
        out = tmp_path / f"{codec}-{half}"
        writer.prepare(out, writer.dataset_metadata(spec))
        writer.write_shard(spec, 0, out)
        ds = WorldGenDataset(out, ["rgb", "normals", "depth", "instance", "flow_fw", "flow_fw_valid"])
        reads[(codec, half)] = [ds[i] for i in range(len(ds))]
    base = reads[("none", False)]
    for key, samples in reads.items():
        for a, b in zip(base, samples):
            assert b["rgb"].dtype == torch.float32 and b["normals"].dtype == torch.float32
            for m in ("depth", "instance", "flow_fw", "flow_fw_valid", "K"):
                assert torch.equal(a[m].nan_to_num(), b[m].nan_to_num()), (key, m)
            tol = 2.0**-11 if key[1] else 0.0
            for m in ("rgb", "normals"):
                assert torch.allclose(a[m], b[m], rtol=tol, atol=tol * 1e-3), (key, m)
    assert not torch.equal(base[0]["rgb"], reads[("piz", True)][0]["rgb"])  # half really is stored


def test_codecs_the_docs_call_portable_open_in_opencv_and_blender(tmp_path):
    """docs/FORMAT.md "Compression": every codec but zstd (and half floats) opens in OpenCV and Blender, zstd in
    neither."""
    import subprocess
    import sys
    from pathlib import Path

    rgb = np.random.default_rng(1).random((6, 8, 3), np.float32)
    cases = [(c, half) for c in ("none", "rle", "zips", "zip", "piz") for half in (False, True)]
    paths = []
    for codec, half in cases:
        paths.append(tmp_path / f"{codec}-{half}.exr")
        planes = {c: rgb[..., k].astype(np.float16 if half else np.float32) for k, c in enumerate("RGB")}
        write_exr(paths[-1], planes, codec)
    if "zstd" in COMPRESSIONS:  # the docs say neither opens it (yet): this fails when that changes
        paths.append(tmp_path / "zstd.exr")
        write_exr(paths[-1], {c: rgb[..., k] for k, c in enumerate("RGB")}, "zstd")
    script = Path(__file__).with_name("other_readers.py")
    subprocess.run(
        [sys.executable, str(script), str(tmp_path / "r.npz"), *map(str, paths)], check=True, capture_output=True
    )
    read = np.load(tmp_path / "r.npz")
    for k, (codec, half) in enumerate(cases):
        expected = rgb.astype(np.float16).astype(np.float32) if half else rgb
        assert f"cv2_{k}" in read and np.array_equal(read[f"cv2_{k}"][..., ::-1], expected), (codec, half)
        assert tuple(read[f"bpy_size_{k}"]) == (8, 6), (codec, half)
        assert np.allclose(read[f"bpy_pixels_{k}"].reshape(6, 8, 4)[::-1, :, :3], expected, atol=1e-7), (codec, half)
    if "zstd" in COMPRESSIONS:
        k = len(cases)
        assert f"cv2_{k}" not in read and tuple(read[f"bpy_size_{k}"]) == (0, 0)
