"""The writer's reused EXR buffers (never handed out twice, back only once written) and its O_DIRECT writes."""

from __future__ import annotations

import errno
import os
import time

import numpy as np
import pytest

from worldgen import writer
from worldgen.buffers import PAGE, PageBuffers
from worldgen.format import SHARDS_DIR, encode_frame, shard_name
from worldgen.pipeline import shard_samples
from worldgen.spec import load_spec


def test_buffers_are_page_aligned_reused_and_never_handed_out_twice():
    pool = PageBuffers()
    a = pool.take(3 * PAGE + 5)
    b = pool.take(3 * PAGE + 5)
    assert a.size == 3 * PAGE + 5 and a.dtype == np.uint8
    assert a.ctypes.data % PAGE == 0 and b.ctypes.data % PAGE == 0
    assert a.ctypes.data != b.ctypes.data and pool.out == 2  # both out: two mappings
    address = a.ctypes.data
    pool.give(a)
    c = pool.take(3 * PAGE + 1)  # same page count: the mapping a had
    assert c.ctypes.data == address and pool.out == 2
    with pytest.raises(ValueError, match="not handed out"):
        pool.give(a)  # given back already
    with pytest.raises(ValueError, match="not handed out"):
        pool.give(np.zeros(8, np.uint8))


def test_idle_buffers_beyond_the_cap_are_dropped():
    pool = PageBuffers(max_free_bytes=2 * PAGE)
    a, b = pool.take(2 * PAGE), pool.take(2 * PAGE)
    address_a = a.ctypes.data
    pool.give(a)
    pool.give(b)  # over the cap: dropped
    c, d = pool.take(2 * PAGE), pool.take(2 * PAGE)
    assert c.ctypes.data == address_a and d.ctypes.data != address_a and pool.out == 2


def test_a_buffer_is_not_reused_before_its_file_is_written(tiny_spec_path, tmp_path, monkeypatch):
    """The sealing thread is made slow, so the next frames are encoded while a frame's files still wait to be
    written: had its buffers been given back early, a later frame would overwrite them and the file on disk
    would hold that frame's bytes. Every file is compared with a fresh-array encoding of its sample."""
    spec = load_spec(tiny_spec_path, ["dataset.frames=4", 'outputs.compression="none"'])
    real_seal, takes = writer.seal_files, []
    real_take = writer.FRAME_BUFFERS.take

    def slow_seal(folder, files, *args):
        time.sleep(0.15)
        return real_seal(folder, files, *args)

    def counting_take(nbytes):
        takes.append(real_take(nbytes))
        return takes[-1]

    monkeypatch.setattr(writer, "seal_files", slow_seal)
    monkeypatch.setattr(writer.FRAME_BUFFERS, "take", counting_take)
    out = tmp_path / "out"
    writer.prepare(out, writer.dataset_metadata(spec))
    writer.write_shard(spec, 0, out)
    assert writer.FRAME_BUFFERS.out == 0  # every buffer came back
    folder, compared = out / SHARDS_DIR / shard_name(0), 0
    for sample in shard_samples(spec, 0):
        for name, data in encode_frame(tmp_path, sample.stem, sample.arrays, sample.metadata, "none"):
            expected = data.tobytes() if isinstance(data, np.ndarray) else data
            assert (folder / name).read_bytes() == expected, name
            compared += isinstance(data, np.ndarray)
    assert compared == len(takes) > 0
    # a second shard reuses the first one's buffers (the point of the pool)
    addresses = {t.ctypes.data for t in takes}
    writer.write_shard(spec, 1, out)
    assert {t.ctypes.data for t in takes[compared:]} <= addresses


@pytest.mark.parametrize("size", [1, PAGE - 1, PAGE, PAGE + 1, 3 * PAGE + 5])
@pytest.mark.parametrize("aligned", [True, False])
def test_create_file_writes_whole_pages_directly_and_the_rest_through_the_cache(tmp_path, monkeypatch, size, aligned):
    payload = np.random.default_rng(size).integers(0, 256, size, dtype=np.uint8)
    if aligned:
        data = PageBuffers().take(size)
        data[:] = payload
    else:
        data = np.frombuffer(b"\0" + payload.tobytes(), np.uint8)[1:]  # one byte past an aligned start
    flags, real_open = [], os.open
    monkeypatch.setattr(os, "open", lambda path, fl, *a: flags.append(fl) or real_open(path, fl, *a))
    fd = writer.create_file(tmp_path / "f", memoryview(data))
    os.close(fd)
    assert (tmp_path / "f").read_bytes() == payload.tobytes()
    direct = [bool(fl & os.O_DIRECT) for fl in flags]
    assert direct == ([True] if aligned and size >= PAGE else [False])


@pytest.mark.parametrize("refused", ["open", "write"])
def test_create_file_falls_back_to_a_plain_write_where_o_direct_is_refused(tmp_path, monkeypatch, refused):
    """tmpfs refuses O_DIRECT at open; a device may refuse an alignment at the first write: both are EINVAL."""
    size = 2 * PAGE + 7
    data = PageBuffers().take(size)
    data[:] = np.arange(size) % 251
    real_open, real_write, fds = os.open, os.write, set()

    def fake_open(path, fl, *a):
        if fl & os.O_DIRECT and refused == "open":
            raise OSError(errno.EINVAL, "Invalid argument")
        fd = real_open(path, fl, *a)
        (fds.add if fl & os.O_DIRECT else fds.discard)(fd)  # a closed descriptor's number is reused
        return fd

    def fake_write(fd, view):
        if fd in fds:
            raise OSError(errno.EINVAL, "Invalid argument")
        return real_write(fd, view)

    monkeypatch.setattr(os, "open", fake_open)
    monkeypatch.setattr(os, "write", fake_write)
    os.close(writer.create_file(tmp_path / "f", memoryview(data)))
    assert (tmp_path / "f").read_bytes() == data.tobytes()
