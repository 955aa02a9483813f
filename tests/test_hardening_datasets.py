"""Damaged datasets: edits to dataset.json and manifests are detected, --repair restores exactly the
bad shards byte for byte, the loader names the file, temp folders never outlive a run, a full disk
leaves nothing half-written."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import render_in_process, tree_bytes
from test_hardening_inputs import needs_unshare

from worldgen import pipeline, writer
from worldgen.cli.main import main
from worldgen.data import WorldGenDataset
from worldgen.format import DATASET_FILE, MANIFEST_FILE, SHARDS_DIR, FormatError, write_json
from worldgen.jobs import render_dataset
from worldgen.spec import load_spec

PY = sys.executable


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny spec rendered in-process (3 shards of 1 scene x 3 frames) and its bytes."""
    import textwrap

    from conftest import TINY

    root = tmp_path_factory.mktemp("ref")
    spec_path = root / "tiny.toml"
    spec_path.write_text(textwrap.dedent(TINY))
    spec = load_spec(spec_path)
    out = render_in_process(spec, root / "ds")
    return spec_path, out, tree_bytes(out)


@pytest.fixture
def dataset(reference, tmp_path):
    spec_path, out, _ = reference
    copy = tmp_path / "ds"
    shutil.copytree(out, copy)
    return spec_path, copy


def _edit_json(path, change):
    obj = json.loads(path.read_text())
    change(obj)
    path.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")  # as a hand edit would: checksum left stale


EDITS = {
    "shards emptied": lambda m: m.update(shards=[]),
    "renamed": lambda m: m.update(name="other"),
    "shape changed": lambda m: m["modalities"][0].update(shape=[1, 1, 3]),
    "checksum removed": lambda m: m.pop("checksum"),
}


@pytest.mark.parametrize("edit", EDITS, ids=list(EDITS))
def test_dataset_json_edit_is_detected(dataset, capsys, edit):
    spec_path, ds = dataset
    _edit_json(ds / DATASET_FILE, EDITS[edit])
    assert main(["inspect", str(ds), "--verify"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{ds / DATASET_FILE}: " in err and "--repair" in err, err
    with pytest.raises(FormatError, match=str(ds / DATASET_FILE)):
        WorldGenDataset(ds, ["depth"])
    before = tree_bytes(ds)
    assert main(["render", str(spec_path), "--out", str(ds), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--repair" in err and "choose a new --out" in err, err
    assert tree_bytes(ds) == before  # refused before anything was written


def test_repair_rewrites_dataset_json(dataset, reference, capsys):
    spec_path, ds = dataset
    _edit_json(ds / DATASET_FILE, EDITS["shards emptied"])
    assert main(["render", str(spec_path), "--out", str(ds), "--repair", "--workers", "1"]) == 0
    assert "0 shards rendered (0 repaired), 3 already finished, 0 failed" in capsys.readouterr().out
    assert tree_bytes(ds) == reference[2]


def test_manifest_without_files(dataset, capsys):
    spec_path, ds = dataset
    manifest = ds / SHARDS_DIR / "000001" / MANIFEST_FILE
    _edit_json(manifest, lambda m: m.pop("files"))
    assert main(["inspect", str(ds)]) == 0  # listing trusts the shard index; --verify reads every manifest
    capsys.readouterr()
    assert main(["inspect", str(ds), "--verify"]) == 1
    out, err = capsys.readouterr()
    assert f"bad file: {manifest}: was edited or damaged" in err and "damaged shards: 000001" in out
    loader = WorldGenDataset(ds, ["depth"])  # opens from the index; the manifest is read with the shard's first sample
    with pytest.raises(FormatError, match=str(manifest)):
        [loader[i] for i in range(len(loader))]
    assert main(["render", str(spec_path), "--out", str(ds), "--quiet"]) == 1  # not "already finished"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(manifest) in err and "--repair" in err, err


def test_sealed_manifest_without_files_is_refused(dataset):
    """Even a manifest whose checksum was recomputed after the edit must have its tables."""
    from worldgen.format import seal_json

    _, ds = dataset
    manifest = ds / SHARDS_DIR / "000000" / MANIFEST_FILE
    m = json.loads(manifest.read_text())
    del m["files"]
    write_json(manifest, seal_json(m))
    with pytest.raises(FormatError, match=f"{manifest}: manifest without its files/samples tables"):
        WorldGenDataset(ds, ["depth"])[0]


def test_repair_rerenders_exactly_the_bad_shards(dataset, reference, capsys):
    spec_path, ds = dataset
    shards = ds / SHARDS_DIR
    flipped = shards / "000001" / "000001-cam0-0002.depth.exr"
    data = bytearray(flipped.read_bytes())
    data[len(data) // 2] ^= 0xFF
    flipped.write_bytes(bytes(data))
    (shards / "000002" / "000002-cam0-0000.npz").unlink()
    intact = (shards / "000000").stat().st_ino

    # a plain rerun trusts manifests (cheap) and changes nothing; inspect --verify says what to do
    assert main(["render", str(spec_path), "--out", str(ds), "--quiet"]) == 0
    assert main(["inspect", str(ds), "--verify"]) == 1
    out, err = capsys.readouterr()
    assert f"bad file: {flipped}: checksum mismatch" in err and "000002-cam0-0000.npz: missing" in err
    assert f"damaged shards: 000001, 000002 (`worldgen render SPEC --out {ds} --repair` re-renders exactly these" in out

    assert main(["render", str(spec_path), "--out", str(ds), "--repair", "--workers", "1"]) == 0
    out, err = capsys.readouterr()
    assert "2 shards rendered (2 repaired), 1 already finished, 0 failed" in out
    assert "re-rendering damaged shard 1:" in err and "re-rendering damaged shard 2:" in err
    assert (shards / "000000").stat().st_ino == intact  # the intact shard was not touched
    assert tree_bytes(ds) == reference[2]  # byte-identical to the original render
    assert main(["inspect", str(ds), "--verify"]) == 0


def test_loader_names_the_file_without_verify(dataset):
    _, ds = dataset
    exr = ds / SHARDS_DIR / "000000" / "000000-cam0-0001.rgb.exr"
    damaged = bytearray(exr.read_bytes())
    damaged[:8] = bytes(8)  # same size: only decoding can tell
    exr.write_bytes(bytes(damaged))
    npz = ds / SHARDS_DIR / "000001" / "000001-cam0-0000.npz"
    npz.write_bytes(b"PK\x03\x04" + b"x" * (npz.stat().st_size - 4))
    data = WorldGenDataset(ds, ["rgb", "flow_fw_valid"], verify=False)
    with pytest.raises(FormatError, match=f"^{exr}: cannot decode"):
        data[1]  # scene 0, frame 1
    with pytest.raises(FormatError, match=f"^{npz}: cannot decode"):
        data[3]  # scene 1, frame 0
    with pytest.raises(FormatError, match=f"^{exr}: checksum mismatch"):
        WorldGenDataset(ds, ["rgb"])[1]
    truncated = ds / SHARDS_DIR / "000001" / "000001-cam0-0001.depth.exr"
    truncated.write_bytes(truncated.read_bytes()[:100])
    with pytest.raises(FormatError, match=f"^{truncated}: checksum mismatch"):  # the size is checked even unverified
        WorldGenDataset(ds, ["depth"], verify=False)[4]


def test_temp_folders_are_removed_at_the_end_of_every_run(tiny_spec_path, tmp_path, monkeypatch):
    """A worker killed mid-shard leaves a .tmp-* folder; the run that outlives it removes it before it returns."""
    from distributed import Client, LocalCluster

    spec = load_spec(tiny_spec_path)
    out = tmp_path / "ds"
    real = pipeline.generate_scene

    def leave_debris(spec, index):
        (out / SHARDS_DIR / f".tmp-{index:06d}-killed").mkdir()  # what a SIGKILLed worker leaves
        return real(spec, index)

    monkeypatch.setattr(pipeline, "generate_scene", leave_debris)
    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc,
        Client(lc) as client,
    ):
        report = render_dataset(spec, out, progress=False, client=client)
    assert report.rendered == [0, 1, 2]
    assert sorted(p.name for p in (out / SHARDS_DIR).iterdir()) == ["000000", "000001", "000002"]


def test_non_finite_pose_never_reaches_a_shard(tiny_spec_path, tmp_path):
    """A finite spec whose arithmetic overflows fails the shard once (deterministic), and publishes nothing."""
    from distributed import Client, LocalCluster

    spec = load_spec(tiny_spec_path, ["camera.orbit.radius=1e300", "camera.orbit.height=1e300", "dataset.scenes=1"])
    with (
        LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0") as lc,
        Client(lc) as client,
    ):
        report = render_dataset(spec, tmp_path / "ds", progress=False, client=client)
    assert [f.shard for f in report.failed] == [0]
    assert "is not finite" in report.failed[0].error
    assert sorted(p.name for p in (tmp_path / "ds" / SHARDS_DIR).iterdir()) == []


def _in_small_tmpfs(size: str, script: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["unshare", "-r", "-m", "sh", "-c", f"mount -t tmpfs -o size={size} none $MNT && {script}"],
        capture_output=True,
        text=True,
        timeout=240,
        env=os.environ,
    )


@needs_unshare
def test_full_disk_before_dataset_json(tiny_spec_path, tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    os.environ["MNT"] = str(mnt)
    try:  # 8 kB: dataset.json (16 kB) cannot be written
        r = _in_small_tmpfs(
            "8k", f"{PY} -m worldgen.cli.main render {tiny_spec_path} --out $MNT/ds --quiet; echo rc=$?; ls -A $MNT"
        )
    finally:
        del os.environ["MNT"]
    assert r.stderr.count("\n") == 1 and "No space left on device" in r.stderr and "Traceback" not in r.stderr
    assert r.stdout.splitlines() == ["rc=1"]  # and the tmpfs is empty: no dataset folder, no 0-byte temp file


@needs_unshare
def test_full_disk_mid_render(tiny_spec_path, tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    os.environ["MNT"] = str(mnt)
    try:  # 512 kB: dataset.json and one shard (~310 kB, uncompressed EXR) fit, the second does not
        r = _in_small_tmpfs(
            "512k",
            f"{PY} -m worldgen.cli.main render {tiny_spec_path} --out $MNT/ds --quiet "
            f"--workers 1 --retries 1; echo rc=$?; ls -A $MNT/ds/shards; "
            f"{PY} -m worldgen.cli.main inspect $MNT/ds --verify",
        )
    finally:
        del os.environ["MNT"]
    lines = r.stdout.splitlines()
    assert "rc=1" in lines, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    failed = [line for line in r.stderr.splitlines() if "failed: OSError" in line or "No space left" in line]
    assert failed, r.stderr
    shards = lines[lines.index("rc=1") + 1 :]
    finished = [s for s in shards if not s.startswith(" ") and s.isdigit()]
    assert finished and not any(s.startswith(".tmp-") for s in shards), shards  # no debris; finished ones intact
    assert f"verify: {len(finished)} shards checked, 0 bad files" in r.stdout


def test_repair_never_mixes_specs(dataset, reference, capsys, tmp_path):
    """--repair trusts the spec only where the folder cannot say otherwise."""
    spec_path, ds = dataset
    other = tmp_path / "other.toml"
    other.write_text(spec_path.read_text().replace("seed = 11", "seed = 12"))
    _edit_json(ds / DATASET_FILE, EDITS["renamed"])  # damaged, but it still says which spec it holds
    before = tree_bytes(ds)
    assert main(["render", str(other), "--out", str(ds), "--repair", "--quiet"]) == 1
    assert "holds a dataset of another spec" in capsys.readouterr().err
    assert tree_bytes(ds) == before

    foreign = tmp_path / "foreign"  # a shard copied in from a dataset of another spec
    writer.prepare(foreign, writer.dataset_metadata(load_spec(other)))
    writer.write_shard(load_spec(other), 1, foreign)
    shutil.rmtree(ds / SHARDS_DIR / "000001")
    shutil.copytree(foreign / SHARDS_DIR / "000001", ds / SHARDS_DIR / "000001")
    assert main(["render", str(spec_path), "--out", str(ds), "--repair", "--workers", "1"]) == 0
    assert "000001/manifest.json: rendered from another spec" in capsys.readouterr().err
    assert tree_bytes(ds) == reference[2]
