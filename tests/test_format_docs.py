"""docs/FORMAT.md "Reading the files with other tools": every example runs as written and reads our values."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from worldgen import writer
from worldgen.data import WorldGenDataset
from worldgen.spec import load_spec

DOC = Path(__file__).resolve().parents[1] / "docs" / "FORMAT.md"
# What each example leaves behind, saved for the comparison (appended to the example, in a fresh interpreter).
SAVE = {
    "cv2": "import numpy as np; np.save('out.npy', bgr)",
    "bpy": "np.save('out.npy', rgb)",
    "OpenEXR": "import numpy as np; np.savez('out.npz', depth=depth, ids=ids)",
    "np.load": "np.savez('out.npz', K=K, valid=valid, poses=poses)",
}


def examples() -> list[str]:
    section = DOC.read_text().split("## Reading the files with other tools", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_examples_are_two_lines_each():
    blocks = examples()
    assert len(blocks) == 4 and all(len(b.strip().splitlines()) == 2 for b in blocks)


def test_examples_read_our_values(tiny_spec_path, tmp_path):
    spec = load_spec(tiny_spec_path, ["dataset.scenes=1", "dataset.frames=2"])
    root = tmp_path / "out" / "pile"
    writer.prepare(root, writer.dataset_metadata(spec))
    writer.write_shard(spec, 0, root)
    ours = WorldGenDataset(root, ["rgb", "depth", "instance", "flow_fw_valid"], metadata=("K", "object_poses"))[0]
    rgb = ours["rgb"].numpy().transpose(1, 2, 0)
    for block in examples():
        tool = next(t for t in SAVE if t in block)
        (tmp_path / "out.npy").unlink(missing_ok=True)
        run = subprocess.run([sys.executable, "-c", block + SAVE[tool]], cwd=tmp_path, capture_output=True, text=True)
        assert run.returncode == 0, f"{tool} example failed: {run.stderr[-2000:]}"
        if tool == "cv2":
            assert np.array_equal(np.load(tmp_path / "out.npy")[..., ::-1], rgb)
        elif tool == "bpy":
            assert np.allclose(np.load(tmp_path / "out.npy"), rgb, rtol=1e-6, atol=1e-7)
        elif tool == "OpenEXR":
            got = np.load(tmp_path / "out.npz")
            assert np.array_equal(got["depth"], ours["depth"][0].numpy())
            assert got["ids"].dtype == np.uint32 and np.array_equal(got["ids"], ours["instance"][0].numpy())
        else:
            got = np.load(tmp_path / "out.npz")
            assert np.array_equal(got["K"], ours["K"].numpy()) and np.array_equal(got["poses"], ours["object_poses"])
            assert np.array_equal(got["valid"], ours["flow_fw_valid"][0].numpy())
