"""Signals to the whole process group (a terminal's Ctrl-C, a batch scheduler's SIGTERM at the wall-time
limit): one line, exit 128 + signal, workers gone, only resumable state left, and the rerun byte-identical."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import render_in_process, tree_bytes

from worldgen import index, writer
from worldgen.format import SHARDS_DIR
from worldgen.spec import load_spec

PY = sys.executable
ARGS = ["--set", "dataset.scenes=8", "--set", "camera.resolution=[64,48]"]


def _group_alive(pgid: int) -> list[str]:
    r = subprocess.run(["ps", "-o", "pid=,stat=,args=", "-g", str(pgid)], capture_output=True, text=True)
    return [line for line in r.stdout.splitlines() if " Z" not in line and "<defunct>" not in line]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_to_the_group(tiny_spec_path, tmp_path, sig):
    out = tmp_path / "ds"
    proc = subprocess.Popen(
        [
            PY,
            "-m",
            "worldgen.cli.main",
            "render",
            str(tiny_spec_path),
            "--out",
            str(out),
            "--workers",
            "2",
            "--quiet",
            *ARGS,
        ],
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline and not list((out / SHARDS_DIR).glob("0*")):
        time.sleep(0.05)
    os.killpg(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, (proc.returncode, err)
    word = "interrupted" if sig == signal.SIGINT else "terminated (SIGTERM)"
    assert err == f"worldgen: {word}; rerun the same command to resume\n", err  # no worker tracebacks, no warnings
    deadline = time.time() + 30
    while _group_alive(proc.pid) and time.time() < deadline:
        time.sleep(0.2)
    assert not _group_alive(proc.pid)  # every worker stopped
    names = sorted(p.name for p in (out / SHARDS_DIR).iterdir())
    assert names and all(n.isdigit() for n in names), names  # finished shards only: no .tmp-* folder
    assert len(names) < 8, "the signal came after the render finished"

    spec = load_spec(tiny_spec_path, [a for a in ARGS if a != "--set"])
    for s in writer.pending_shards(out, spec):  # resume
        writer.write_shard(spec, s, out)
    index.rebuild(out, writer.dataset_metadata(spec))  # as a resumed render ends (its partial segment replaced)
    assert tree_bytes(out) == tree_bytes(render_in_process(spec, tmp_path / "ref"))
