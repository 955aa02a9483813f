"""Datasets on object storage: render, resume, inspect, load and export against a real S3 API server.

The server is moto's (``ThreadedMotoServer``) on 127.0.0.1, spoken to over HTTP by s3fs/botocore in this
process and in the Dask workers a render spawns; nothing is patched. Credentials and the endpoint come the
way a user gives them (``AWS_*`` environment variables, docs/FORMAT.md "Object storage").
"""

from __future__ import annotations

import json
import tomllib

import fsspec
import numpy as np
import pytest
import torch
from conftest import TINY, render_in_process, tree_bytes
from moto.server import ThreadedMotoServer

from worldgen import writer
from worldgen.cli.main import main
from worldgen.data import WorldGenDataset, WorldGenStream
from worldgen.export import DONE_MARKER, export_dataset
from worldgen.format import MANIFEST_FILE, SHARDS_DIR, FormatError
from worldgen.spec import validate_data
from worldgen.storage import location

MODALITIES = ["rgb", "depth", "instance", "flow_fw", "flow_fw_valid"]


@pytest.fixture(scope="module")
def s3():
    """An S3 endpoint on a free local port and a filesystem that talks to it; a fresh bucket per test."""
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    env = {
        "AWS_ACCESS_KEY_ID": "testing",
        "AWS_SECRET_ACCESS_KEY": "testing",
        "AWS_DEFAULT_REGION": "us-east-1",
        "AWS_ENDPOINT_URL": f"http://{host}:{port}",
    }
    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)  # inherited by the Dask workers a render spawns
        fs = fsspec.filesystem("s3", skip_instance_cache=True)
        yield fs
    server.stop()


@pytest.fixture
def bucket(s3, request):
    name = "wg-" + request.node.name.replace("_", "-")[:40].lower().strip("-")
    s3.mkdir(name)
    yield f"s3://{name}"
    s3.rm(name, recursive=True)


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "tiny.toml"
    data = TINY.replace("scenes = 3\nframes = 3", "scenes = 3\nframes = 2")
    path.write_text(data)
    return path


@pytest.fixture(scope="module")
def local(spec_path, tmp_path_factory):
    """The same spec rendered to a local folder: what every remote result must equal."""
    return render_in_process(
        validate_data(tomllib.loads(spec_path.read_text()), "tiny.toml"), tmp_path_factory.mktemp("local") / "ds"
    )


def remote_bytes(s3, url: str) -> dict[str, bytes]:
    """Every object under the prefix, keyed by its path below it (as tree_bytes keys local files)."""
    prefix = url.split("://", 1)[1].rstrip("/")
    s3.invalidate_cache()
    return {key[len(prefix) + 1 :]: s3.cat_file(key) for key in sorted(s3.find(prefix))}


def samples(ds) -> list[dict]:
    return [ds[i] for i in range(len(ds))]


def assert_equal_samples(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            assert x[k].dtype == y[k].dtype and torch.equal(x[k], y[k]), k


def test_render_inspect_load_export_on_s3(s3, bucket, spec_path, local, tmp_path, capsys):
    url = f"{bucket}/datasets/tiny"
    assert main(["render", str(spec_path), "--out", url, "--workers", "1", "--quiet"]) == 0
    # the same bytes as a local render, index included; no temp objects, no lock
    assert remote_bytes(s3, url) == tree_bytes(local)

    capsys.readouterr()
    assert main(["inspect", url, "--verify"]) == 0
    out = capsys.readouterr().out
    assert "shards: 3/3 finished, 6 samples" in out and "verify: 3 shards checked, 0 bad files" in out, out

    assert_equal_samples(samples(WorldGenDataset(url, MODALITIES)), samples(WorldGenDataset(local, MODALITIES)))
    pairs_remote, pairs_local = (
        WorldGenDataset(url, ["depth"], pairs=True),
        WorldGenDataset(local, ["depth"], pairs=True),
    )
    assert len(pairs_remote) == len(pairs_local) == 3
    assert torch.equal(pairs_remote[2]["T_1_0"], pairs_local[2]["T_1_0"])
    stream = sorted((int(s["scene"]), int(s["frame"])) for s in WorldGenStream(url, ["depth"], seed=3))
    assert stream == [(s, f) for s in range(3) for f in range(2)]

    export_dataset(url, "webdataset", tmp_path / "from-s3")
    export_dataset(local, "webdataset", tmp_path / "from-disk")
    assert tree_bytes(tmp_path / "from-s3") == tree_bytes(tmp_path / "from-disk")

    # a flipped byte in an object is found by verification and by the loader
    key = f"{url.split('://')[1]}/{SHARDS_DIR}/000001/000001-cam0-0001.depth.exr"
    data = bytearray(s3.cat_file(key))
    data[-1] ^= 1
    s3.pipe_file(key, bytes(data))
    assert main(["inspect", url, "--verify"]) == 1
    assert f"bad file: s3://{key}: checksum mismatch" in capsys.readouterr().err
    with pytest.raises(FormatError, match="checksum mismatch"):
        samples(WorldGenDataset(url, ["depth"]))
    assert main(["render", str(spec_path), "--out", url, "--workers", "1", "--quiet", "--repair"]) == 0
    assert remote_bytes(s3, url) == tree_bytes(local)


def test_unfinished_shard_is_absent_and_resume_finishes_only_the_missing(
    s3, bucket, spec_path, local, tmp_path, capsys
):
    """A killed render on S3: shard 0 published, shard 1 uploaded without its manifest, shard 2 never begun."""
    url = f"{bucket}/tiny"
    spec = validate_data(tomllib.loads(spec_path.read_text()), "tiny.toml")
    writer.prepare(location(url), writer.dataset_metadata(spec))
    writer.write_shard(spec, 0, url)
    shard1 = f"{url.split('://')[1]}/{SHARDS_DIR}/000001"
    for name, data in tree_bytes(local / SHARDS_DIR / "000001").items():
        if name != MANIFEST_FILE:
            s3.pipe_file(f"{shard1}/{name}", data)  # every file, the manifest never written

    ds = WorldGenDataset(url, ["depth"])
    assert sorted({int(ds[i]["scene"]) for i in range(len(ds))}) == [0]
    capsys.readouterr()
    assert main(["inspect", url]) == 0
    out = capsys.readouterr().out
    assert "shards: 1/3 finished, 2 samples" in out and "unfinished shards: 000001, 000002" in out, out

    assert main(["render", str(spec_path), "--out", url, "--workers", "1"]) == 0
    assert "2 shards rendered, 1 already finished, 0 failed" in capsys.readouterr().out
    assert remote_bytes(s3, url) == tree_bytes(local)
    assert main(["render", str(spec_path), "--out", url, "--workers", "1"]) == 0
    assert "0 shards rendered, 3 already finished, 0 failed" in capsys.readouterr().out
    index = f"{url.split('://')[1]}/index"
    for key in s3.find(index):
        s3.rm_file(key)
    s3.pipe_file(f"{index}/segment-{'0' * 64}.npy", b"not this segment's bytes")
    assert main(["inspect", url, "--reindex", "--verify"]) == 0  # the index rewritten from the manifests
    assert remote_bytes(s3, url) == tree_bytes(local)


def test_debris_with_stale_files_is_cleared_before_resume(s3, bucket, spec_path, local):
    """Debris that a rerun would not overwrite (a file the shard does not have) is removed at the next start."""
    url = f"{bucket}/tiny"
    spec = validate_data(tomllib.loads(spec_path.read_text()), "tiny.toml")
    root = location(url)
    writer.prepare(root, writer.dataset_metadata(spec))
    stray = f"{url.split('://')[1]}/{SHARDS_DIR}/000002/leftover.exr"
    s3.pipe_file(stray, b"half an upload")
    assert writer.pending_shards(root, spec) == [0, 1, 2]
    writer.prepare(root, writer.dataset_metadata(spec))
    assert not s3.exists(stray)


def test_bad_url_is_one_line(s3, spec_path, capsys):
    assert main(["inspect", "s3://no-such-bucket-here/ds"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "s3://no-such-bucket-here/ds/dataset.json" in err, err


def test_local_file_url_is_a_local_folder(local):
    assert location(f"file://{local}") == local
    ds = WorldGenDataset(f"file://{local}", ["depth"])
    assert len(ds) == 6 and np.isfinite(ds[0]["K"].numpy()).all()


def test_export_to_s3_uploads_every_file_then_the_marker(s3, bucket, local, tmp_path, capsys):
    url = f"{bucket}/exports/tiny-wds"
    assert main(["export", str(local), "--to", "webdataset", "--out", url, "--quiet"]) == 0
    export_dataset(local, "webdataset", tmp_path / "disk")
    objects = remote_bytes(s3, url)
    marker = json.loads(objects.pop(DONE_MARKER))
    assert objects == tree_bytes(tmp_path / "disk")  # the same files, byte for byte, at the same relative paths
    assert marker == {"format": "webdataset", "items": 6, "files": len(objects)}
    # a prefix that holds objects is refused in one line, and nothing is written
    capsys.readouterr()
    assert main(["export", str(local), "--to", "coco", "--out", url, "--quiet"]) != 0
    err = capsys.readouterr().err.strip()
    assert "holds objects already" in err and len(err.splitlines()) == 1, err
    assert remote_bytes(s3, url).keys() == {*objects, DONE_MARKER}
