"""EXR files: written with OpenEXR, read with OpenEXR or, when uncompressed, as a NumPy view.

OpenEXR's Python module decodes every channel of a file into fresh arrays; for the
uncompressed scanline files this project writes that costs several times a plain read of the
bytes. An uncompressed scanline EXR is a header, an offset table and one chunk per row
(``int32 y, int32 size`` then each channel's row, channels in name order), so its pixels can be
used in place. :func:`read_channels` takes that view only after checking every structural field
(magic, single-part scanline, channel list, compression, line order, offset table, each chunk's
y and size); anything else (compressed, tiled, multi-part, unexpected) is decoded by OpenEXR.

Writing the same files through OpenEXR's Python module copies every channel twice on the way
(its own interleaving after ``ascontiguousarray``), on the rendering thread of every frame. So an
uncompressed file of one pixel type is assembled here, in one copy: the header is
OpenEXR's own, taken once per layout (channel names, pixel type, size) from a file OpenEXR
writes, and only kept when :func:`uncompressed_view` reads that file back as the layout above;
the offsets and rows follow it. The bytes equal OpenEXR's (tested per modality); every other
codec, and any layout the check refuses, is written by OpenEXR.
"""

from __future__ import annotations

import os
import struct
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import OpenEXR

# `[outputs] compression` names -> OpenEXR codecs (all lossless; ZSTD needs OpenEXR >= 3.4).
COMPRESSIONS = {
    name: getattr(OpenEXR, attr)
    for name, attr in [
        ("none", "NO_COMPRESSION"),
        ("rle", "RLE_COMPRESSION"),
        ("zips", "ZIPS_COMPRESSION"),
        ("zip", "ZIP_COMPRESSION"),
        ("piz", "PIZ_COMPRESSION"),
        ("zstd", "ZSTD_COMPRESSION"),
    ]
    if hasattr(OpenEXR, attr)
}

_MAGIC = 20000630
_PIXEL_TYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}  # EXR UINT, HALF, FLOAT
_WRITABLE = (np.float16, np.float32, np.uint32)

Take = Callable[[int], np.ndarray]  # nbytes -> a uint8 array of that size to lay a file out in


def fresh(nbytes: int) -> np.ndarray:
    """The default :data:`Take`: a new array."""
    return np.empty(nbytes, np.uint8)


def write_exr(path: Path, channels: dict[str, np.ndarray], compression: str = "zip") -> None:
    """A single-part scanline EXR of HALF/FLOAT/UINT channels (float16/float32/uint32); deterministic bytes."""
    data = encode_exr(path, channels, compression)
    if data is not None:
        with open(path, "wb") as f:
            f.write(data)


def encode_exr(
    path: Path, channels: dict[str, np.ndarray], compression: str = "zip", take: Take = fresh
) -> np.ndarray | None:
    """The file :func:`write_exr` would write, as bytes for the caller to write to ``path`` (uncompressed
    files, :func:`uncompressed_bytes`, laid out in ``take(nbytes)``), or None once OpenEXR has written ``path``
    itself (every other case)."""
    if compression not in COMPRESSIONS:
        raise ValueError(f"EXR compression {compression!r}: this OpenEXR knows {sorted(COMPRESSIONS)}")
    for name, arr in channels.items():
        if arr.dtype not in _WRITABLE:
            raise TypeError(f"EXR channel {name}: dtype {arr.dtype} (expected float16, float32 or uint32)")
    data = uncompressed_bytes(channels, take) if compression == "none" else None
    if data is None:
        _openexr_write(path, channels, compression)
    return data


def _openexr_write(path: Path | str, channels: dict[str, np.ndarray], compression: str) -> None:
    header = {"compression": COMPRESSIONS[compression], "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {k: np.ascontiguousarray(v) for k, v in channels.items()}, num_threads=0).write(str(path))


def uncompressed_bytes(channels: dict[str, np.ndarray], take: Take = fresh) -> np.ndarray | None:
    """The bytes (uint8) OpenEXR writes for these channels uncompressed, laid out by NumPy in ``take(nbytes)``
    (a fresh array, or a reused one: :class:`worldgen.buffers.PageBuffers`); None when the channels are not
    all 2-D of one shape and pixel type, or OpenEXR's file of that layout is not the layout
    :func:`uncompressed_view` reads (then OpenEXR must write it, and nothing is taken)."""
    arrays = list(channels.values())
    first = arrays[0] if arrays else None
    if first is None or first.ndim != 2 or any(a.shape != first.shape or a.dtype != first.dtype for a in arrays):
        return None
    layout = _layout(tuple(channels), first.dtype, first.shape)
    if layout is None:
        return None
    header, order = layout
    height, width = first.shape
    row = len(order) * width * first.dtype.itemsize
    start = len(header) + 8 * height
    data = take(start + height * (8 + row))
    data[: len(header)] = np.frombuffer(header, np.uint8)
    data[len(header) : start].view("<u8")[:] = start + (8 + row) * np.arange(height, dtype=np.uint64)
    rows = data[start:].reshape(height, 8 + row)
    heads = rows[:, :8].view("<i4")
    heads[:, 0], heads[:, 1] = np.arange(height), row
    pixels = rows[:, 8:].view(first.dtype.newbyteorder("<")).reshape(height, len(order), width)
    for k, name in enumerate(order):
        pixels[:, k] = channels[name]
    return data


_LAYOUTS: dict[tuple, tuple[bytes, list[str]] | None] = {}


def _layout(names: tuple[str, ...], dtype: np.dtype, shape: tuple[int, ...]) -> tuple[bytes, list[str]] | None:
    """(OpenEXR's header bytes, the channels in file order) of an uncompressed file of this layout, from a
    file of zeros OpenEXR writes once per process and layout; None if that file is not the plain layout."""
    key = (tuple(sorted(names)), dtype.str, shape)
    if key not in _LAYOUTS:
        fd, tmp = tempfile.mkstemp(suffix=".exr", prefix="worldgen-layout-")
        os.close(fd)
        try:
            _openexr_write(tmp, {n: np.zeros(shape, dtype) for n in key[0]}, "none")
            raw = np.fromfile(tmp, np.uint8)
        finally:
            os.unlink(tmp)
        view = uncompressed_view(raw)
        if view is None or sorted(view) != list(key[0]) or any(v.shape != shape for v in view.values()):
            _LAYOUTS[key] = None
        else:
            end = _header(bytes(raw[:_HEADER_MAX]))[0]
            _LAYOUTS[key] = (bytes(raw[:end]), list(view))
    return _LAYOUTS[key]


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """Every channel of an EXR file, decoded by OpenEXR (any codec, any layout)."""
    with OpenEXR.File(str(path), separate_channels=True, num_threads=0) as f:
        return {name: ch.pixels for name, ch in f.channels().items()}


def read_channels(path: Path, data: np.ndarray) -> dict[str, np.ndarray]:
    """The channels of the EXR whose bytes are ``data`` (read from ``path``): views into ``data`` when it is
    an uncompressed scanline file, else OpenEXR's decode of ``path``."""
    view = uncompressed_view(data)
    return view if view is not None else read_exr(path)


def uncompressed_view(data: np.ndarray) -> dict[str, np.ndarray] | None:
    """Channel name -> (H, W) view into ``data`` (uint8) for an uncompressed single-part scanline EXR, else None."""
    try:
        header = _header(bytes(data[:_HEADER_MAX]))
    except (struct.error, ValueError, IndexError, UnicodeDecodeError):
        return None
    if header is None:
        return None
    end, channels, (x0, y0, x1, y1) = header
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if width <= 0 or height <= 0 or len({dt for _, dt in channels}) != 1:
        return None
    dtype = channels[0][1]
    row = len(channels) * width * dtype.itemsize
    chunk = 8 + row
    start = end + 8 * height
    if len(data) != start + height * chunk:
        return None
    offsets = data[end:start].view("<u8")
    if not np.array_equal(offsets, start + chunk * np.arange(height, dtype=np.uint64)):
        return None
    rows = data[start:].reshape(height, chunk)
    heads = rows[:, :8].copy().view("<i4")  # (H, 2): y, data size
    if not (np.array_equal(heads[:, 0], np.arange(y0, y1 + 1)) and np.all(heads[:, 1] == row)):
        return None
    pixels = rows[:, 8:].view(dtype).reshape(height, len(channels), width)
    return {name: pixels[:, k] for k, (name, _) in enumerate(channels)}


_HEADER_MAX = 1 << 14  # far more than any header this project writes; longer ones go to OpenEXR


def _header(raw: bytes):
    """(end of header, [(channel, dtype)], data window) of an uncompressed single-part scanline EXR, else None."""
    magic, version = struct.unpack_from("<iI", raw, 0)
    if magic != _MAGIC or version & 0xFF != 2 or version & ~0xFF & ~0x400:  # only the long-names flag allowed
        return None
    pos, attrs = 8, {}
    while raw[pos] != 0:
        name_end = raw.index(b"\0", pos)
        type_end = raw.index(b"\0", name_end + 1)
        (size,) = struct.unpack_from("<i", raw, type_end + 1)
        attrs[raw[pos:name_end]] = raw[type_end + 5 : type_end + 5 + size]
        pos = type_end + 5 + size
    if (
        attrs.get(b"compression") != b"\0"
        or attrs.get(b"lineOrder") != b"\0"
        or attrs.get(b"type", b"scanlineimage") != b"scanlineimage"
    ):
        return None
    channels, chlist, k = [], attrs[b"channels"], 0
    while chlist[k] != 0:
        name_end = chlist.index(b"\0", k)
        ptype, _, xs, ys = struct.unpack_from("<iB3xii", chlist, name_end + 1)
        if ptype not in _PIXEL_TYPES or xs != 1 or ys != 1:
            return None
        channels.append((chlist[k:name_end].decode(), _PIXEL_TYPES[ptype]))
        k = name_end + 17
    return pos + 1, channels, struct.unpack("<4i", attrs[b"dataWindow"])
