"""Spec + shard index -> samples in memory: the one place where generation, rendering and sensors meet.

A :class:`Sample` is one camera's frame of one scene: its arrays (the modalities dataset.json lists for
that camera, docs/FORMAT.md) and its metadata (what the NPZ holds). :func:`shard_samples` yields a
shard's samples in file order (scene, camera, frame), lazily, so a writer can seal each while the next
renders; :func:`scene_samples` does the same for one scene. Everything here is a pure function of the
spec and an index and writes no files: the shard writer (:mod:`worldgen.writer`) turns samples into a
shard; previews, the closed loop and consumers can use them directly.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from . import __version__
from .format import FORMAT_VERSION, regular_plan, sample_stem
from .generators import class_names, generate_scene
from .renderers import Renderer, make_renderer
from .scene import Scene
from .sensors.pipeline import camera_entries, render_camera
from .spec import Spec
from .tasks import metadata as task_metadata
from .transforms import invert

__all__ = [
    "Sample",
    "check_finite",
    "dataset_metadata",
    "frame_metadata",
    "generate_scene",
    "render_samples",
    "scene_samples",
    "scenes_of",
    "shard_count",
    "shard_samples",
]


@dataclass(frozen=True)
class Sample:
    """One camera's frame of one scene, as the shard stores it (``<stem>.exr`` + ``<stem>.npz``)."""

    scene: int
    camera: str
    frame: int
    arrays: dict[str, np.ndarray]  # modality name -> array
    metadata: dict[str, np.ndarray]  # the NPZ's content (:func:`frame_metadata`)

    @property
    def stem(self) -> str:
        return sample_stem(self.scene, self.camera, self.frame)


def shard_count(spec: Spec) -> int:
    return -(-spec.dataset.scenes // spec.dataset.scenes_per_shard)


def scenes_of(spec: Spec, shard: int) -> list[int]:
    """Scene indices of one shard: ``k*S ... min((k+1)*S, scenes) - 1``."""
    k = spec.dataset.scenes_per_shard
    return list(range(shard * k, min((shard + 1) * k, spec.dataset.scenes)))


def dataset_metadata(spec: Spec) -> dict:
    """The content of dataset.json: fully determined by the spec (no clocks, no host names)."""
    cameras = camera_entries(spec)  # the rig's cameras ([[sensors]]), or cam0
    union: dict[str, dict] = {}
    for cam in cameras:  # every modality once, described at the first camera that has it
        for m in cam["modalities"]:
            union.setdefault(m["name"], m)
    frames = spec.dataset.frames
    return {
        "format_version": FORMAT_VERSION,
        "worldgen_version": __version__,
        "name": spec.dataset.name,
        "spec": spec.model_dump(mode="json"),
        "spec_sha256": spec.sha256(),
        "fps": spec.dataset.fps,
        "frames_per_scene": frames,
        "cameras": cameras,
        "class_names": class_names(spec),
        "modalities": list(union.values()),
        "shard_plan": regular_plan(spec.dataset.scenes, spec.dataset.scenes_per_shard),  # format.plan_of reads it
    }


def frame_metadata(scene: Scene, cam_index: int, frame: int) -> dict[str, np.ndarray]:
    """A sample's NPZ content: time, camera (intrinsics, poses), every object's id, class, pose, visibility."""
    cam = scene.cameras[cam_index]
    return {
        "scene": np.int64(scene.index),
        "frame": np.int64(frame),
        "timestamp": np.float64(scene.timestamp(frame)),
        "camera": np.str_(cam.name),
        "K": cam.intrinsics(frame),
        "camera_model": np.str_(cam.model),
        "camera_max_angle": np.float64(cam.max_angle),
        "camera_to_world": cam.poses[frame],
        "world_to_camera": invert(cam.poses[frame]),
        "resolution": np.array([cam.width, cam.height], dtype=np.int64),
        "object_ids": np.array([o.instance_id for o in scene.objects], dtype=np.uint32),
        "object_names": np.array([o.name for o in scene.objects], dtype=np.str_),
        "object_classes": np.array([o.semantic_class for o in scene.objects], dtype=np.uint32),
        "object_poses": np.array([o.poses[frame] for o in scene.objects], dtype=np.float64).reshape(-1, 4, 4),
        "object_parents": np.array([o.parent or "" for o in scene.objects], dtype=np.str_),
        "object_visible": np.array([o.visible_at(frame) for o in scene.objects], dtype=bool),
        "class_names": np.array(scene.class_names, dtype=np.str_),
        **task_metadata(scene.task),  # gap / forest / dodge scenes (docs/FORMAT.md "Task scenes")
    }


def check_finite(meta: dict[str, np.ndarray], scene: int, camera: str, frame: int) -> None:
    """Poses and intrinsics must be finite: a spec whose magnitudes overflow fails here, before any shard exists."""
    for key in ("K", "camera_to_world", "world_to_camera", "object_poses", "timestamp"):
        if not np.all(np.isfinite(meta[key])):
            raise FloatingPointError(
                f"scene {scene} camera {camera} frame {frame}: {key} is not finite (a spec "
                f"value too large for float64 arithmetic?)"
            )


def render_samples(spec: Spec, scene: Scene, renderer: Renderer, modalities: Iterable[str]) -> Iterator[Sample]:
    """Every camera's frames of a generated ``scene``, its sensors applied, with metadata checked finite."""
    wanted = frozenset(modalities)
    for c, cam in enumerate(scene.cameras):
        for frame, arrays in enumerate(render_camera(spec, scene, c, renderer, wanted)):
            meta = frame_metadata(scene, c, frame)
            check_finite(meta, scene.index, cam.name, frame)
            yield Sample(scene.index, cam.name, frame, arrays, meta)


def scene_samples(spec: Spec, index: int, renderer: Renderer | None = None) -> Iterator[Sample]:
    """Scene ``index``'s samples with the spec's ``[outputs]`` (the renderer made from the spec unless given)."""
    scene = generate_scene(spec, index)
    yield from render_samples(
        spec, scene, make_renderer(spec) if renderer is None else renderer, spec.outputs.modalities()
    )


def shard_samples(spec: Spec, shard: int) -> Iterator[Sample]:
    """Shard ``shard``'s samples in file order; one renderer serves all its scenes."""
    renderer = make_renderer(spec)
    for index in scenes_of(spec, shard):
        yield from scene_samples(spec, index, renderer)
