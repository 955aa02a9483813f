"""worldgen.pipeline: a shard's samples in memory are exactly what the writer stores, and making them writes nothing."""

from __future__ import annotations

import os

import numpy as np

from worldgen import pipeline, writer
from worldgen.data import WorldGenDataset
from worldgen.format import SHARDS_DIR, load_manifest, shard_name
from worldgen.spec import load_spec


def test_shard_samples_are_the_written_samples(tiny_spec_path, tmp_path):
    spec = load_spec(tiny_spec_path)
    samples = list(pipeline.shard_samples(spec, 1))
    assert [(s.scene, s.camera, s.frame) for s in samples] == [(1, "cam0", f) for f in range(spec.dataset.frames)]

    writer.prepare(tmp_path, writer.dataset_metadata(spec))
    writer.write_shard(spec, 1, tmp_path)
    manifest = load_manifest(tmp_path / SHARDS_DIR / shard_name(1))
    assert [e["files"][0].split(".")[0] for e in manifest["samples"]] == [s.stem for s in samples]
    ds = WorldGenDataset(tmp_path, ["depth", "instance"])
    for s, stored in zip(samples, (ds[i] for i in range(len(ds)))):
        assert np.array_equal(s.arrays["depth"], stored["depth"].numpy().squeeze())
        assert np.array_equal(s.arrays["instance"], stored["instance"].numpy().squeeze())


def test_samples_are_lazy_and_write_no_files(tiny_spec_path, tmp_path, monkeypatch):
    spec = load_spec(tiny_spec_path)
    generated = []
    real = pipeline.generate_scene
    monkeypatch.setattr(pipeline, "generate_scene", lambda spec, i: generated.append(i) or real(spec, i))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    it = pipeline.shard_samples(spec, 2)
    assert generated == []  # nothing runs until the first sample is asked for
    first = next(it)
    assert generated == [2] and first.metadata["scene"] == 2
    assert os.listdir(work) == []


def test_scene_samples_use_the_renderer_given(tiny_spec_path):
    spec = load_spec(tiny_spec_path)
    calls = []

    class Counting:
        name = "counting"

        def __init__(self):
            self.inner = pipeline.make_renderer(spec)

        def render(self, scene, camera, modalities):
            calls.append(camera)
            return self.inner.render(scene, camera, modalities)

    assert len(list(pipeline.scene_samples(spec, 0, Counting()))) == spec.dataset.frames
    assert calls == [0]
