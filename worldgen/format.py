"""Shard format v3: the contract every consumer reads (written down in docs/FORMAT.md).

This module is the only place that knows file names, channel names and dtypes. It writes
deterministic bytes (same arrays -> same files), writes every file atomically, and reads
files back with their checksums verified.

v2 writes one EXR per image modality (``<stem>.<modality>.exr``), so a reader decodes only
what it asks for and every EXR reader opens the picture (``<stem>.rgb.exr`` holds plain
``R G B`` channels and nothing else). v1 (one ``<stem>.exr`` with ``<modality>.<c>`` channels)
stays readable; ``worldgen upgrade`` rewrites it as v3. v3 changed dataset.json only: a spec's regular
shard plan is described by three numbers (``shard_plan``) instead of one entry per shard, so 10^6 shards
open in milliseconds (:func:`plan_of`); shards and manifests are v2's.
"""

from __future__ import annotations

import gc
import hashlib
import io
import json
import os
import re
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import blake3
import numpy as np

from .exr import COMPRESSIONS, Take, encode_exr, fresh, read_exr, write_exr  # noqa: F401  (re-exported: the format's EXR I/O)
from .storage import Location, RemotePath, location

FORMAT_VERSION = 3  # of dataset.json: v3 describes a spec's shard plan instead of listing every shard
READABLE_VERSIONS = (1, 2, 3)
SHARD_VERSION = 3  # a manifest's format_version: v3 records each file's blake3 where v1/v2 recorded sha256
READABLE_SHARD_VERSIONS = (1, 2, 3)
FILE_DIGEST = "blake3"  # the digest a v3 manifest records per file: 5x sha256's speed here, as collision-resistant
HALF_MODALITIES = ("rgb", "normals")  # stored as 16-bit floats with `[outputs] half_float = true`
DATASET_FILE = "dataset.json"
MANIFEST_FILE = "manifest.json"
SHARDS_DIR = "shards"


@dataclass(frozen=True)
class Modality:
    name: str
    file: str  # "exr" or "npz"
    channels: tuple[str, ...]  # EXR channel suffixes; () for NPZ arrays
    dtype: str
    units: str
    convention: str
    layout: str = "image"  # "image": (H, W[, C]) per pixel; "array": sensor arrays of their own shape (ToF, events)

    def shape(self, width: int, height: int) -> list[int]:
        return [height, width] + ([len(self.channels)] if len(self.channels) > 1 else [])

    def exr_channels(self, version: int = FORMAT_VERSION) -> list[str]:
        """EXR channel names, in component order: v2's rgb is the default layer (R, G, B) every viewer shows."""
        if self.file != "exr":
            return []
        if version >= 2 and self.name == "rgb":
            return list(self.channels)
        return [f"{self.name}.{c}" for c in self.channels]

    def describe(self, width: int, height: int, shape: list[int] | None = None) -> dict:
        shape = self.shape(width, height) if shape is None else list(shape)
        return {
            "name": self.name,
            "file": self.file,
            "dtype": self.dtype,
            "shape": shape,
            "channels": self.exr_channels(),
            "units": self.units,
            "convention": self.convention,
        }


MODALITIES: dict[str, Modality] = {
    m.name: m
    for m in [
        Modality(
            "rgb", "exr", ("R", "G", "B"), "float32", "linear radiance, [0, 1] nominal", "scene-referred linear RGB"
        ),
        Modality(
            "depth",
            "exr",
            ("Z",),
            "float32",
            "metres",
            "z along the optical axis (camera-frame z), +inf where no surface",
        ),
        Modality(
            "normals",
            "exr",
            ("X", "Y", "Z"),
            "float32",
            "unit vector",
            "surface normal in the OpenCV camera frame, facing the camera; 0 on background",
        ),
        Modality(
            "flow_fw",
            "exr",
            ("U", "V"),
            "float32",
            "pixels",
            "where this pixel's surface point lands in frame f+1, minus its pixel centre; x right, y down",
        ),
        Modality(
            "flow_bw",
            "exr",
            ("U", "V"),
            "float32",
            "pixels",
            "where this pixel's surface point lands in frame f-1, minus its pixel centre; x right, y down",
        ),
        Modality("instance", "exr", ("ID",), "uint32", "id", "object instance id, 0 = background"),
        Modality("semantic", "exr", ("ID",), "uint32", "id", "semantic class id, 0 = background (dataset class_names)"),
        Modality(
            "flow_fw_valid",
            "npz",
            (),
            "bool",
            "mask",
            "flow_fw is defined: point in front of the camera, inside the image and unoccluded in frame f+1",
        ),
        Modality("flow_bw_valid", "npz", (), "bool", "mask", "flow_bw is defined (as flow_fw_valid, for frame f-1)"),
        Modality(
            "boundary",
            "npz",
            (),
            "bool",
            "mask",
            "occlusion boundary: a 4-neighbour has another instance id or a relative depth step above the threshold",
        ),
    ]
}

# Sensor modalities (worldgen.sensors; docs/FORMAT.md "Sensors"): written for the cameras whose [[sensors]] entry
# asks for them; dataset.json's per-camera entries list them with concrete shapes.
MODALITIES.update(
    {
        m.name: m
        for m in [
            Modality(
                "disparity",
                "exr",
                ("D",),
                "float32",
                "pixels",
                "rectified stereo: fx * baseline / depth at this camera's pixels (left: match at u - d, right: u + d); "
                "0 where no surface",
            ),
            Modality(
                "tof_depth",
                "npz",
                (),
                "float32",
                "metres",
                "ToF zone value: mean depth of the strongest return, "
                "quantised to the bin width, noise and dropout applied; 0 where status != 5",
                "array",
            ),
            Modality(
                "tof_status",
                "npz",
                (),
                "uint8",
                "code",
                "ToF zone status (ST target_status): 5 valid, "
                "1 no signal (dropout), 255 no target (too few returns in range)",
                "array",
            ),
            Modality(
                "tof_histogram",
                "npz",
                (),
                "float32",
                "returns per ray",
                "ToF noise-free photon-return histogram per zone over [0, max_range) in bin_width bins",
                "array",
            ),
            Modality(
                "tof_zones",
                "npz",
                (),
                "float64",
                "pixels",
                "ToF zone rectangles [u0, v0, u1, v1] in this camera's pinhole (undistorted) image",
                "array",
            ),
            Modality(
                "tof_exact",
                "npz",
                (),
                "float32",
                "metres",
                "realistic ToF's ground truth: the exact model's "
                "noise-free reading at this frame's time; 0 where tof_exact_status != 5",
                "array",
            ),
            Modality(
                "tof_exact_status", "npz", (), "uint8", "code", "status of tof_exact: 5 valid, 255 no target", "array"
            ),
            Modality(
                "tof_targets",
                "npz",
                (),
                "float32",
                "metres",
                "realistic ToF: the two strongest returns per zone "
                "(strongest first), noisy, quantised; 0 where tof_target_status != 5",
                "array",
            ),
            Modality(
                "tof_target_status",
                "npz",
                (),
                "uint8",
                "code",
                "status of each target: 5 valid, 1 no signal, 3 sigma too high, 255 no target (SNR below min_snr)",
                "array",
            ),
            Modality(
                "tof_sigma",
                "npz",
                (),
                "float32",
                "metres",
                "realistic ToF: range noise (1 sigma) of each target",
                "array",
            ),
            Modality(
                "tof_signal", "npz", (), "float32", "photons", "realistic ToF: signal photons of each target", "array"
            ),
            Modality(
                "tof_time",
                "npz",
                (),
                "float64",
                "seconds",
                "realistic ToF: [middle of the reading's integration since frame 0, age of the reading at this frame]",
                "array",
            ),
            Modality(
                "tof_image",
                "exr",
                ("Z",),
                "float32",
                "metres",
                "ToF reading upsampled: each zone's tof_depth over the pixels that look through it; "
                "0 outside or invalid",
            ),
            Modality(
                "events_x", "npz", (), "uint16", "pixels", "event column, events of the interval [f, f+1]", "array"
            ),
            Modality("events_y", "npz", (), "uint16", "pixels", "event row", "array"),
            Modality("events_t", "npz", (), "int64", "microseconds", "event time since frame 0, sorted", "array"),
            Modality("events_p", "npz", (), "int8", "polarity", "+1 ON (brighter), -1 OFF (darker)", "array"),
            Modality(
                "event_frame",
                "exr",
                ("P", "N"),
                "uint32",
                "events",
                "ON (P) and OFF (N) event counts per pixel over the interval [f, f+1]",
            ),
            Modality(
                "event_voxel",
                "npz",
                (),
                "float32",
                "polarity",
                "voxel grid (H, W, B): polarity summed into B temporal bins over [f, f+1], linear in time",
            ),
        ]
    }
)

# Task modalities (worldgen.tasks; docs/FORMAT.md "Task scenes"): written by the gap / forest / dodge generators.
MODALITIES.update(
    {
        m.name: m
        for m in [
            Modality(
                "gap_mask",
                "npz",
                (),
                "bool",
                "mask",
                "gap: the pixel looks into a hole of the foreground wall (its ray crosses the wall's face plane inside "
                "the wall and its surface lies behind that plane)",
            ),
            Modality(
                "imo_mask", "npz", (), "bool", "mask", "dodge: the pixel sees an independently moving (thrown) object"
            ),
            Modality(
                "free_mask",
                "npz",
                (),
                "bool",
                "mask",
                "gap: through a hole at least robot_radius inside its rim; forest: no obstacle within free_distance "
                "along the ray",
            ),
            Modality(
                "safe_point",
                "npz",
                (),
                "float64",
                "pixels",
                "ideal safe point (u, v) from the ground truth (gap: thesis eq. 5.12; forest: centre of the largest "
                "free region around the goal direction); NaN where undefined",
                "array",
            ),
        ]
    }
)

# Spec output names -> the modalities they produce.
OUTPUT_MODALITIES = {"flow_fw": ("flow_fw", "flow_fw_valid"), "flow_bw": ("flow_bw", "flow_bw_valid")}


def expand_outputs(outputs: list[str]) -> list[str]:
    return [m for o in outputs for m in OUTPUT_MODALITIES.get(o, (o,))]


def sample_stem(scene: int, camera: str, frame: int) -> str:
    return f"{scene:06d}-{camera}-{frame:04d}"


def shard_name(shard: int) -> str:
    return f"{shard:06d}"


def exr_name(stem: str, modality: str, version: int = FORMAT_VERSION) -> str:
    """The EXR file holding ``modality`` of sample ``stem``: v2 one file per modality, v1 one per sample."""
    return f"{stem}.{modality}.exr" if version >= 2 else f"{stem}.exr"


# --- byte-level I/O -------------------------------------------------------------------------------


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    """sha256 of a local or remote (:mod:`worldgen.storage`) file, read in blocks."""
    return digest_file(path, "sha256")


# A shard manifest's ``files`` entry is ``{<digest>: hex, bytes: n}``; the key names the algorithm.
_DIGESTS: dict[str, Callable[[], Any]] = {"blake3": blake3.blake3, "sha256": hashlib.sha256}


def new_digest(algorithm: str = FILE_DIGEST):
    """A fresh hash object of a manifest digest (``update``, ``hexdigest``); one thread, GIL released."""
    return _DIGESTS[algorithm]()


def entry_digest(entry: dict) -> tuple[str, str]:
    """(algorithm, hex digest) that a manifest ``files`` entry records."""
    for algorithm in _DIGESTS:
        if algorithm in entry:
            return algorithm, entry[algorithm]
    raise KeyError(f"no known digest in {sorted(entry)}")


def digest_bytes(data, algorithm: str = FILE_DIGEST) -> str:
    h = new_digest(algorithm)
    h.update(data)
    return h.hexdigest()


def digest_file(path: Path, algorithm: str = FILE_DIGEST) -> str:
    """The digest of a local or remote (:mod:`worldgen.storage`) file, read in blocks into one buffer."""
    with path.open("rb") if hasattr(path, "open") else open(path, "rb", buffering=0) as f:
        return digest_stream(f, algorithm)[0]


def digest_stream(f, algorithm: str = FILE_DIGEST) -> tuple[str, int]:
    """(digest, bytes) of what is left to read of an open binary file, read in blocks into one reused
    buffer (a fresh block per read costs its page faults, a fifth of the hashing)."""
    h, buffer, size = new_digest(algorithm), memoryview(bytearray(1 << 20)), 0
    while n := f.readinto(buffer):
        h.update(buffer[:n])
        size += n
    return h.hexdigest(), size


def matches_entry(data, entry: dict) -> bool:
    """Whether ``data`` (bytes-like) is the file a manifest ``files`` entry describes: its size and digest."""
    algorithm, expected = entry_digest(entry)
    return len(data) == entry["bytes"] and digest_bytes(data, algorithm) == expected


def file_matches_entry(path: Path, entry: dict) -> bool:
    """:func:`matches_entry` for a local or remote file, read once in blocks."""
    algorithm, expected = entry_digest(entry)
    return path.stat().st_size == entry["bytes"] and digest_file(path, algorithm) == expected


def png_bytes(image: np.ndarray) -> bytes:
    """PNG of an RGB (H, W, 3) or grey (H, W) image, uint8 or uint16, by OpenCV: the one PNG encoder of worldgen
    and its consumers (the same pixels give the same bytes)."""
    import cv2  # only pictures need it

    if image.ndim == 3:
        image = image[..., ::-1]  # OpenCV stores BGR
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image))
    if not ok:
        raise ValueError(f"PNG encoding failed for an image of shape {image.shape}, dtype {image.dtype}")
    return buf.tobytes()


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """:func:`png_bytes` of ``image`` written atomically to ``path`` (its folder created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, png_bytes(image))
    return path


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write via a temp file in the same folder + fsync + rename: readers see all or nothing.

    On an object store (:class:`worldgen.storage.RemotePath`) one PUT already shows all or nothing."""
    if isinstance(path, RemotePath):
        path.write_bytes(data)
        return
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk or a signal: leave no partial temp file behind
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: Path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


# --- sealed JSON: dataset.json and manifest.json carry the sha256 of their own content --------------

CHECKSUM_KEY = "checksum"


def json_checksum(obj: dict) -> str:
    """``sha256:`` + hex digest of the canonical JSON (keys sorted, no spaces, ASCII) of ``obj`` minus its checksum."""
    body = {k: v for k, v in obj.items() if k != CHECKSUM_KEY}
    return "sha256:" + sha256_bytes(
        json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()
    )


def seal_json(obj: dict) -> dict:
    """``obj`` with its checksum: any later edit of the file is detected by :func:`check_json_seal`."""
    return {**obj, CHECKSUM_KEY: json_checksum(obj)}


def check_json_seal(obj, path: Location, hint: str) -> None:
    """Raise FormatError naming ``path`` unless ``obj`` is a JSON object whose checksum matches its content.

    Format v1 predates the seal: a v1 file without a checksum is accepted (``worldgen upgrade`` seals it).
    """
    if not isinstance(obj, dict):
        raise FormatError(f"{path}: not a JSON object; {hint}")
    if obj.get("format_version") == 1 and CHECKSUM_KEY not in obj:
        return
    if obj.get(CHECKSUM_KEY) != json_checksum(obj):
        what = "has no checksum" if CHECKSUM_KEY not in obj else "was edited or damaged (its checksum does not match)"
        raise FormatError(f"{path}: {what}; {hint}")


def _read_json(path: Location, what: str):
    """Parsed JSON of ``path``; any read or parse problem is a FormatError naming the file.

    The cyclic garbage collector is off while parsing: JSON holds no cycles, and the 10^5 small objects
    of a large dataset.json set it off over and over (5x the parse time, bench/bench_index.py)."""
    try:
        data = path.read_bytes()
        enabled = gc.isenabled()
        gc.disable()
        try:
            return json.loads(data, parse_constant=_no_constant)
        finally:
            if enabled:
                gc.enable()
    except (OSError, ValueError, RecursionError) as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise FormatError(f"{path}: unreadable {what}: {e}") from None


def _no_constant(name: str):
    raise ValueError(f"{name} is not JSON (worldgen never writes it)")


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An .npz (zip of .npy, deflated) with fixed timestamps, so equal arrays give equal bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w") as f:
                np.lib.format.write_array(f, np.asarray(arrays[name]), allow_pickle=False)
    return buf.getvalue()


def read_npz(data: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# --- frame encoding -------------------------------------------------------------------------------


def exr_planes(name: str, arr: np.ndarray, version: int = FORMAT_VERSION, half: bool = False) -> dict[str, np.ndarray]:
    """The EXR channels of one modality's array (H, W[, C]), in the stored dtype."""
    mod = MODALITIES[name]
    arr = np.asarray(arr, dtype=mod.dtype)
    if half and name in HALF_MODALITIES:
        arr = arr.astype(np.float16)
    names = mod.exr_channels(version)
    return {names[0]: arr} if len(names) == 1 else {c: arr[..., k] for k, c in enumerate(names)}


def encode_frame(
    folder: Path,
    stem: str,
    arrays: dict[str, np.ndarray],
    meta: dict[str, np.ndarray],
    compression: str = "none",
    half: bool = False,
    take: Take = fresh,
) -> list[tuple[str, np.ndarray | bytes | None]]:
    """One sample's files, ``stem.npz`` (masks, metadata) then one ``stem.<modality>.exr`` per image modality,
    as (name, bytes) for the caller to write, or (name, None) for a file already written into ``folder``
    (compressed EXR: OpenEXR encodes to a path). Handing the bytes over lets the writer put them on disk
    and hash them from memory in its sealing thread, off the rendering thread. ``take(nbytes)`` gives the
    arrays uncompressed EXR files are laid out in (default: fresh ones)."""
    npz = dict(meta)
    files: list[tuple[str, np.ndarray | bytes | None]] = []
    for name in sorted(arrays):
        if MODALITIES[name].file == "npz":
            npz[name] = np.asarray(arrays[name], dtype=MODALITIES[name].dtype)
            continue
        file, planes = exr_name(stem, name), exr_planes(name, arrays[name], half=half)
        files.append((file, encode_exr(folder / file, planes, compression, take)))
    return [(f"{stem}.npz", npz_bytes(npz)), *files]


def write_frame(
    folder: Path,
    stem: str,
    arrays: dict[str, np.ndarray],
    meta: dict[str, np.ndarray],
    compression: str = "none",
    half: bool = False,
) -> list[str]:
    """Write one sample's files (:func:`encode_frame`) into ``folder`` and return their names.

    The caller writes into a private folder that becomes visible only as a whole (see writer.py), so
    these files need no atomic rename of their own.
    """
    files = encode_frame(folder, stem, arrays, meta, compression, half)
    for name, data in files:
        if isinstance(data, np.ndarray):
            data.tofile(folder / name)
        elif data is not None:
            (folder / name).write_bytes(data)
    return [name for name, _ in files]


def decode_exr(
    channels: dict[str, np.ndarray], names: list[str], version: int = FORMAT_VERSION
) -> dict[str, np.ndarray]:
    """Modality arrays (H, W[, C], the modality's dtype) from decoded EXR channels (as written by ``version``)."""
    out = {}
    for name in names:
        mod = MODALITIES[name]
        planes = [channels[c] for c in mod.exr_channels(version)]
        arr = planes[0] if len(planes) == 1 else np.stack(planes, axis=-1)
        out[name] = arr if arr.dtype == mod.dtype else arr.astype(mod.dtype)
    return out


class FormatError(ValueError):
    """A dataset file is missing, corrupt or not of this format; the message names the file."""


REPAIR_HINT = "`worldgen render SPEC --out DIR --repair` restores it"


def load_dataset_json(root: str | Path | Location) -> dict:
    """The sealed dataset.json of ``root`` (a folder, a path object or a URL: :func:`worldgen.storage.location`)."""
    path = location(root) / DATASET_FILE
    if not path.is_file():
        raise FormatError(f"{path}: no such file (not a WorldGen dataset)")
    meta = _read_json(path, "dataset.json")
    version = meta.get("format_version") if isinstance(meta, dict) else None
    if version not in READABLE_VERSIONS:
        raise FormatError(
            f"{path}: format version {version!r}, this reader knows {', '.join(map(str, READABLE_VERSIONS))}"
        )
    check_json_seal(meta, path, REPAIR_HINT + " from the spec")
    return meta


_SHARD_ID = re.compile(r"^[0-9]{6}$")


class ShardPlan:
    """The planned shards of a dataset, finished or not, by shard number k (folder ``shards/{k:06d}``).

    Regular (dataset.json v3 ``shard_plan``, what a spec makes): shard k holds scenes ``k*S ...
    min((k+1)*S, scenes) - 1`` and ``len(scenes) * frames * cameras`` samples, so nothing per shard is
    stored or built. Listed (``shards``: v1, v2, and v3 folders of one shard per episode): the entries as
    written. Readers go through this class, never through dataset.json's keys.
    """

    def __init__(
        self,
        count: int,
        scenes: int = 0,
        per_shard: int = 1,
        samples_per_scene: int = 0,
        listed: list[dict] | None = None,
    ):
        self._count, self._scenes, self._per, self._sps = count, scenes, per_shard, samples_per_scene
        self._listed: dict[int, dict] | None = None
        self._numbers: np.ndarray | None = None
        if listed is not None:
            self._listed = {int(e["id"]): e for e in listed}
            self._numbers = np.array(sorted(self._listed), np.int64)

    def __len__(self) -> int:
        return self._count

    @property
    def numbers(self) -> np.ndarray:
        """Every planned shard number, ascending (int64)."""
        if self._numbers is None:
            self._numbers = np.arange(self._count, dtype=np.int64)
        return self._numbers

    def ids(self) -> Iterator[str]:
        return (shard_name(k) for k in self.numbers.tolist())

    def scenes(self, k: int) -> list[int]:
        if self._listed is not None:
            return list(self._listed[k]["scenes"])
        return list(range(k * self._per, min((k + 1) * self._per, self._scenes)))

    def samples(self, k: int) -> int | None:
        """The shard's planned sample count; None when only its manifest knows (an episode)."""
        if self._listed is not None:
            return self._listed[k]["samples"]
        return len(self.scenes(k)) * self._sps

    def entries(self) -> Iterator[dict]:
        """``{id, scenes, samples}`` per shard in number order, one at a time (v2's ``shards`` list)."""
        return (
            {"id": shard_name(k), "scenes": self.scenes(k), "samples": self.samples(k)} for k in self.numbers.tolist()
        )

    def positions(self, shards: np.ndarray) -> np.ndarray:
        """Positions in :attr:`numbers` of planned shard numbers ``shards``."""
        return shards if self._listed is None else np.searchsorted(self.numbers, shards)

    def holds(self, shards: np.ndarray) -> bool:
        """Whether every number of the ascending array ``shards`` is a planned shard."""
        if not len(shards):
            return True
        if self._listed is None:
            return bool(shards[0] >= 0 and shards[-1] < self._count)
        return bool(np.isin(shards, self.numbers).all())

    def missing(self, shards: np.ndarray) -> np.ndarray:
        """Planned shard numbers not in the ascending array of planned numbers ``shards`` (ascending)."""
        if len(shards) == self._count:
            return np.zeros(0, np.int64)
        lacking = np.ones(self._count, bool)
        lacking[self.positions(shards)] = False
        return self.numbers[lacking]

    def __eq__(self, other) -> bool:
        """Same shards holding the same scenes (sample counts aside: an episode's are known when run)."""
        if not isinstance(other, ShardPlan) or len(self) != len(other):
            return False
        if self._listed is None and other._listed is None:
            return (self._scenes, self._per) == (other._scenes, other._per) or not len(self)
        return bool(np.array_equal(self.numbers, other.numbers)) and all(
            self.scenes(k) == other.scenes(k) for k in self.numbers.tolist()
        )


def regular_plan(scenes: int, per_shard: int) -> dict:
    """dataset.json's ``shard_plan`` of ``scenes`` scenes, ``per_shard`` to a shard."""
    return {"shards": -(-scenes // per_shard), "scenes": scenes, "scenes_per_shard": per_shard}


def plan_of(meta: dict, where: object = DATASET_FILE) -> ShardPlan:
    """The shard plan of a parsed dataset.json (any readable version, at ``where``, as errors name it);
    FormatError names a malformed field."""
    regular, listed = meta.get("shard_plan"), meta.get("shards")
    if (regular is None) == (listed is None) or (regular is not None and meta.get("format_version", 1) < 3):
        raise FormatError(f"{where}: needs exactly one of shard_plan (v3) and shards")
    if listed is None:
        if (
            not isinstance(regular, dict)
            or not all(
                type(regular.get(k)) is int and regular[k] >= 0 for k in ("shards", "scenes", "scenes_per_shard")
            )
            or regular["scenes_per_shard"] < 1
            or (regular["shards"] != -(-regular["scenes"] // regular["scenes_per_shard"]))
        ):
            raise FormatError(
                f"{where}: shard_plan must be {{shards, scenes, scenes_per_shard}} with "
                f"shards = ceil(scenes / scenes_per_shard), got {regular!r}"
            )
        cameras = meta.get("cameras")
        return ShardPlan(
            regular["shards"],
            regular["scenes"],
            regular["scenes_per_shard"],
            int(meta.get("frames_per_scene", 1)) * (len(cameras) if isinstance(cameras, list) else 1),
        )
    ok = isinstance(listed, list) and all(
        isinstance(e, dict)
        and isinstance(e.get("id"), str)
        and _SHARD_ID.match(e["id"])
        and isinstance(e.get("scenes"), list)
        for e in listed
    )
    if not ok or len({e["id"] for e in listed}) != len(listed):
        raise FormatError(f"{where}: shards must list {{id, scenes, samples}} with distinct 6-digit ids")
    return ShardPlan(len(listed), listed=listed)


def load_manifest(shard_dir: Location) -> dict | None:
    """The shard's manifest, or None when the shard does not exist (no manifest = unfinished).

    A manifest that is unreadable, edited or lacks its tables raises FormatError naming it.
    """
    path = shard_dir / MANIFEST_FILE
    if not path.exists():
        return None
    manifest = _read_json(path, "manifest")
    check_json_seal(manifest, path, REPAIR_HINT + " (re-renders the shard)")
    ok = (
        isinstance(manifest.get("files"), dict)
        and isinstance(manifest.get("samples"), list)
        and all(isinstance(s, dict) and isinstance(s.get("files"), list) for s in manifest["samples"])
    )
    if not ok:
        raise FormatError(f"{path}: manifest without its files/samples tables; {REPAIR_HINT}")
    version = manifest.get("format_version", 1)
    if version not in READABLE_SHARD_VERSIONS:
        raise FormatError(
            f"{path}: shard format_version {version!r} is not one this WorldGen reads "
            f"({', '.join(map(str, READABLE_SHARD_VERSIONS))}); a newer WorldGen wrote it"
        )
    for name, entry in manifest["files"].items():
        if not (isinstance(entry, dict) and isinstance(entry.get("bytes"), int) and any(k in entry for k in _DIGESTS)):
            raise FormatError(
                f"{path}: files entry {name!r} has no bytes and digest ({', '.join(_DIGESTS)}); {REPAIR_HINT}"
            )
    return manifest


def verify_shard(shard_dir: Path) -> list[str]:
    """Problems found in a finished shard, one line each naming the file; empty when it is intact."""
    try:
        manifest = load_manifest(shard_dir)
    except FormatError as e:
        return [str(e)]
    if manifest is None:
        return [f"{shard_dir / MANIFEST_FILE}: missing (shard unfinished)"]
    problems = []
    for name, entry in sorted(manifest["files"].items()):
        path = shard_dir / name
        if not path.is_file():
            problems.append(f"{path}: missing")
        elif not file_matches_entry(path, entry):
            problems.append(f"{path}: checksum mismatch")
    listed = set(manifest["files"]) | {MANIFEST_FILE}
    for path in sorted(shard_dir.iterdir()):
        if path.name not in listed:
            problems.append(f"{path}: not in the manifest")
    return problems
