"""Renderer-independent scene model.

Generators build a :class:`Scene`; renderers read it; nothing else couples them.
Everything is plain data: numpy arrays, trimesh meshes and dataclasses, no hidden state.

Conventions (also in docs/FORMAT.md):
- World frame: right-handed, metres, z up.
- Camera frame: OpenCV (x right, y down, z forward). ``Camera.poses[f]`` is the
  camera-to-world 4x4 transform at frame ``f``.
- Object poses: ``SceneObject.poses[f]`` maps the mesh's local coordinates to world at frame ``f``.
- Pixel (row i, column j) has its centre at image coordinates (u, v) = (j + 0.5, i + 0.5).
- Instance id 0 is background; objects carry ids 1..N, unique within a scene.
- Semantic class id 0 is background; ``Scene.class_names[k]`` names class k.
- ``SceneObject.visible[f] == False``: the object contributes nothing to frame ``f`` (its pose there
  is kept finite but carries no meaning beyond flow, see worldgen.renderers.flow).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh

from .camera_models import check_model


@dataclass
class Material:
    """A principled-BSDF style material; the ray-cast renderer uses only ``base_color``."""

    name: str
    base_color: tuple[float, float, float] = (0.8, 0.8, 0.8)  # linear RGB in [0, 1]
    roughness: float = 0.5
    metallic: float = 0.0
    texture: str | None = None  # path to an image file, UV-mapped
    storey_height: float | None = None  # facades: metres per storey (photoreal renderers draw a window row each)


@dataclass
class SceneObject:
    """A rigid mesh with one pose per frame."""

    name: str
    mesh: trimesh.Trimesh  # local frame, metres
    poses: np.ndarray  # (frames, 4, 4) float64, local-to-world
    instance_id: int
    semantic_class: int
    material: Material
    dynamic: bool = False
    smooth: bool = False  # shade with interpolated vertex normals
    parent: str | None = None  # fragments: name of the object they were broken from
    detached_from: int | None = None  # fragments: first frame at which the piece moves as its own body
    # (frames,) bool: False where the object is not part of the frame's scene (no geometry, no id);
    # None: always visible. An intact object that breaks is visible up to the break, its fragments after.
    visible: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.instance_id < 1:
            raise ValueError(f"object {self.name!r}: instance_id must be >= 1 (0 is background)")
        self.poses = np.asarray(self.poses, dtype=np.float64)
        if self.poses.ndim != 3 or self.poses.shape[1:] != (4, 4):
            raise ValueError(f"object {self.name!r}: poses must be (frames, 4, 4), got {self.poses.shape}")
        if self.visible is not None:
            self.visible = np.asarray(self.visible)
            if self.visible.dtype != bool or self.visible.shape != (len(self.poses),):
                raise ValueError(
                    f"object {self.name!r}: visible must be a bool array of shape ({len(self.poses)},), "
                    f"got {self.visible.dtype} {self.visible.shape}"
                )

    def visible_at(self, frame: int) -> bool:
        """Whether the object is in the scene at ``frame``."""
        return self.visible is None or bool(self.visible[frame])


@dataclass
class Camera:
    """A camera with one camera-to-world pose per frame; pinhole with fixed intrinsics by default.

    ``model`` names the projection (worldgen.camera_models: how K is read per model); ``K_frames``
    gives per-frame intrinsics (zoom) and overrides ``K``; ``fstop``/``focus_distance`` switch on
    depth of field in renderers that simulate optics (ground truth stays a pinhole ray per pixel).
    """

    name: str
    width: int
    height: int
    K: np.ndarray  # (3, 3) intrinsics in pixels, OpenCV
    poses: np.ndarray  # (frames, 4, 4) float64, camera-to-world, OpenCV camera frame
    model: str = "pinhole"  # see worldgen.camera_models.MODELS
    max_angle: float = math.pi  # fisheye models: half field of view, radians
    K_frames: np.ndarray | None = None  # (frames, 3, 3): intrinsics per frame (dynamic focal length)
    fstop: float | None = None  # aperture f-number; None: no depth of field
    focus_distance: float | None = None  # metres along the optical axis (with fstop)

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64)
        self.poses = np.asarray(self.poses, dtype=np.float64)
        if self.K.shape != (3, 3):
            raise ValueError(f"camera {self.name!r}: K must be 3x3")
        if self.poses.ndim != 3 or self.poses.shape[1:] != (4, 4):
            raise ValueError(f"camera {self.name!r}: poses must be (frames, 4, 4), got {self.poses.shape}")
        check_model(self.model)
        if self.K_frames is not None:
            self.K_frames = np.asarray(self.K_frames, dtype=np.float64)
            if self.K_frames.shape != (len(self.poses), 3, 3):
                raise ValueError(f"camera {self.name!r}: K_frames must be (frames, 3, 3), got {self.K_frames.shape}")
        if self.fstop is not None and (self.fstop <= 0 or self.focus_distance is None or self.focus_distance <= 0):
            raise ValueError(f"camera {self.name!r}: depth of field needs fstop > 0 and focus_distance > 0")

    def intrinsics(self, frame: int) -> np.ndarray:
        """K at ``frame``."""
        return self.K if self.K_frames is None else self.K_frames[frame]


@dataclass
class Light:
    """A light source. ``kind`` is "sun" (direction only) or "point" (position only)."""

    kind: str
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    power: float = 3.0  # sun: irradiance in W/m^2 (Blender "strength"); point: watts
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)  # sun: direction light travels, world
    position: tuple[float, float, float] = (0.0, 0.0, 5.0)  # point light, world


@dataclass
class Scene:
    """One generated scene: everything a renderer needs, for every frame."""

    index: int
    seed: int
    fps: float
    frames: int
    objects: list[SceneObject]
    cameras: list[Camera]
    lights: list[Light] = field(default_factory=list)
    class_names: list[str] = field(default_factory=lambda: ["background"])
    background_color: tuple[float, float, float] = (0.05, 0.05, 0.08)
    task: object | None = None  # robot-task ground truth (worldgen.tasks.truth): gap, forest or dodge scenes

    def __post_init__(self) -> None:
        ids = [o.instance_id for o in self.objects]
        if len(set(ids)) != len(ids):
            raise ValueError(f"scene {self.index}: duplicate instance ids")
        things: list[SceneObject | Camera] = [*self.objects, *self.cameras]
        for thing in things:
            if thing.poses.shape[0] != self.frames:
                raise ValueError(
                    f"scene {self.index}: {thing.name!r} has {thing.poses.shape[0]} poses, expected {self.frames}"
                )
        for o in self.objects:
            if not 0 <= o.semantic_class < len(self.class_names):
                raise ValueError(f"object {o.name!r}: semantic class {o.semantic_class} not in class_names")

    def timestamp(self, frame: int) -> float:
        """Time of ``frame`` in seconds from the first frame."""
        return frame / self.fps
