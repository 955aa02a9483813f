"""Exact ground truth by ray casting with Embree (embreex, used directly).

Why a second renderer: the path tracer gives photoreal RGB, but its depth, normals, ids and
especially its motion vectors are sampled, filtered and approximate. Ground truth must not inherit
that. This renderer is an independent, deterministic path that computes every geometric modality
exactly for the scene model, one ray through each pixel centre:

- Embree (float32, vertices relative to the scene's centre) only *finds* the first triangle along
  each ray; the ray parameter is then recomputed in float64 on that triangle's plane from its world
  vertices, so depth and hit points are exact for the mesh to ~1e-12 relative. Barycentric weights
  (float64 Moller-Trumbore) are computed only where they are used: smooth-shaded normals.
- Flow is an exact rigid reprojection of the hit point to the neighbouring frame (object and camera
  motion, no small-motion formula), with an occlusion test by casting into that frame's scene
  (see :mod:`worldgen.renderers.flow`).
- RGB is only a simple Lambert preview (sun lights + ambient, no shadows), flat-coloured unless
  ``textures`` opts in to image and solid-noise albedo (:mod:`worldgen.renderers.texture`).
- An object with ``visible[f] == False`` is left out of frame f's geometry (not hit, not an occluder).

Per ``render()`` call, each frame's world-space geometry (all objects concatenated, with a
face-to-object map and one Embree scene) is built once and shared by frames f-1, f and f+1 (frame
f's forward occlusion casts and frame f+1's primary and backward casts use one build); frames whose
object poses are identical (static scenes) share one build, and all builds share one Embree device.
Each frame is processed in blocks of ``_CHUNK`` pixels, every modality of a block at once, so the
numpy temporaries stay small (no page faults, cache-resident) and are reused; vectors are
component-first (3, N). With ``threads > 1`` the blocks run on a thread pool owned by that
``render()`` call. The default is one thread: a Dask worker pool already runs one process per core.
Results do not depend on the block size or on threads (tested byte for byte).
"""

from __future__ import annotations

import contextlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from embreex import rtcore, rtcore_scene
from embreex.mesh_construction import TriangleMesh

from worldgen.camera_models import RANGE_DEPTH, pixel_centres, unproject
from worldgen.renderers import texture
from worldgen.renderers.common import MODALITIES, gather, motion_transforms, occlusion_boundary, still_objects
from worldgen.renderers.flow import EXACT_OCCLUSION_ABS_TOL, EXACT_OCCLUSION_REL_TOL, reproject
from worldgen.scene import Camera, Scene
from worldgen.transforms import transform_points

TEXTURE_MODES = texture.MODES
AMBIENT = 0.25
SUN_REFERENCE_POWER = 3.0  # a sun of this power gives a Lambert factor of 1 head-on

# Arrays of vectors are component-first, (3, N): numpy gathers and arithmetic on contiguous rows are
# several times faster than on (N, 3) rows, and that is most of the work per pixel. Embree alone
# takes (N, 3) float32, which a transposed view provides.


def intersect_triangles(
    origin: np.ndarray, directions: np.ndarray, v0: np.ndarray, e1: np.ndarray, e2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moller-Trumbore in float64, one triangle per ray (its supporting plane: no bounds test).

    Args:
        origin: (3,) or (3, N) ray origins; directions: (3, N), need not be unit.
        v0, e1, e2: (3, N) first vertex and edges ``v1 - v0``, ``v2 - v0``.

    Returns:
        ``t`` (N,) ray parameter in units of ``|direction|`` (inf where the ray is parallel to the
        plane) and barycentric coordinates ``b1``, ``b2`` (weights of v1 and v2).
    """
    dx, dy, dz = directions
    ox, oy, oz = np.asarray(origin, dtype=np.float64)
    e1x, e1y, e1z = e1
    e2x, e2y, e2z = e2
    px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    sx, sy, sz = ox - v0[0], oy - v0[1], oz - v0[2]
    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
    with np.errstate(divide="ignore", invalid="ignore"):  # det == 0: parallel ray, t = inf below
        inv_det = 1.0 / det
        b1 = (sx * px + sy * py + sz * pz) * inv_det
        b2 = (dx * qx + dy * qy + dz * qz) * inv_det
        t = (e2x * qx + e2y * qy + e2z * qz) * inv_det
    t[~np.isfinite(t)] = np.inf
    return t, b1, b2


_CHUNK = 1 << 15  # pixels per block (and rays per Embree query): block temporaries stay small and reused


def visibility(scene: Scene, frame: int) -> np.ndarray:
    """(n_objects,) bool: which objects are part of ``frame``'s scene (``SceneObject.visible``)."""
    return np.array([o.visible_at(frame) for o in scene.objects], dtype=bool)


def _repeated(row: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) view of one float32 row (stride 0): one ray origin for many rays, without a copy."""
    return np.lib.stride_tricks.as_strided(row, shape=(n, 3), strides=(0, row.itemsize))


class _FrameGeometry:
    """The objects of one frame (those in ``include``, default: the visible ones) in world space,
    concatenated, with an Embree scene over them.

    Embree holds the vertices in float32 relative to ``anchor`` (the centre of their bounding box),
    so its picking is as fine far from the world origin as near it; every ray parameter it returns
    is then recomputed in float64 on the supporting plane of the triangle it found.
    """

    def __init__(
        self, scene: Scene, frame: int, device: rtcore.EmbreeDevice | None = None, include: np.ndarray | None = None
    ):
        include = visibility(scene, frame) if include is None else include
        vertices, faces, face_obj, vertex_normals = [], [], [], []
        offset = 0
        self.face_start = np.zeros(len(scene.objects), dtype=np.int64)  # object k's first face in ``faces``
        n_faces = 0
        for k, obj in enumerate(scene.objects):
            mesh = obj.mesh
            if len(mesh.faces) == 0 or not include[k]:
                continue
            self.face_start[k] = n_faces
            n_faces += len(mesh.faces)
            pose = obj.poses[frame]
            vertices.append(transform_points(pose, np.asarray(mesh.vertices, dtype=np.float64)))
            faces.append(np.asarray(mesh.faces, dtype=np.int64) + offset)
            face_obj.append(np.full(len(mesh.faces), k, dtype=np.int64))
            if obj.smooth:  # normals transform with the inverse transpose (rigid: the rotation)
                normal_matrix = np.linalg.inv(pose[:3, :3]).T
                vertex_normals.append(np.asarray(mesh.vertex_normals, dtype=np.float64) @ normal_matrix.T)
            else:
                vertex_normals.append(np.zeros((len(mesh.vertices), 3)))
            offset += len(mesh.vertices)
        self.empty = offset == 0
        self.vertices = np.concatenate(vertices) if vertices else np.zeros((0, 3))
        self.faces = np.concatenate(faces) if faces else np.zeros((0, 3), dtype=np.int64)
        self.face_obj = np.concatenate(face_obj) if face_obj else np.zeros(0, dtype=np.int64)
        self._vertex_normals = np.ascontiguousarray(
            (np.concatenate(vertex_normals) if vertex_normals else np.zeros((0, 3))).T
        )
        instance_of_obj = np.array([o.instance_id for o in scene.objects], dtype=np.int64)
        self.face_instance = instance_of_obj[self.face_obj] if len(instance_of_obj) else np.zeros(0, np.int64)
        self.smooth_of_obj = np.array([o.smooth for o in scene.objects], dtype=bool)
        # per-face float64 data, component-first
        tri = self.vertices[self.faces]
        self._v0 = np.ascontiguousarray(tri[:, 0].T)
        self._e1 = np.ascontiguousarray((tri[:, 1] - tri[:, 0]).T)
        self._e2 = np.ascontiguousarray((tri[:, 2] - tri[:, 0]).T)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        self._normals = np.ascontiguousarray(np.divide(n, length, out=np.zeros_like(n), where=length > 0).T)
        self._embree = None
        self.anchor = np.zeros(3)
        if not self.empty:
            self.anchor = (self.vertices.min(axis=0) + self.vertices.max(axis=0)) / 2
            self._embree = rtcore_scene.EmbreeScene(device if device is not None else rtcore.EmbreeDevice())
            TriangleMesh(self._embree, (self.vertices - self.anchor).astype(np.float32), self.faces.astype(np.int32))
            # one query builds the BVH now, before threads share the scene
            self._embree.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))

    def first_hit(
        self, origin: np.ndarray, directions: np.ndarray, tfar: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """First surface along each ray: Embree finds the triangle, its plane in float64 gives t.

        Args:
            origin: (3,) or (3, N); directions: (3, N), need not be unit.
            tfar: None, or (N,) ray parameters: only what Embree meets before them counts (a float32
                decision; the t returned for what it meets is exact all the same).

        Returns:
            ``face`` (N,) int64 (-1 on a miss) and ``t`` (N,) float64 in units of ``|direction|``
            (inf on a miss, and where float64 finds the ray parallel to the face's plane).
        """
        n = directions.shape[1]
        face, t = np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
        hit, face_hit, t_hit, _ = self.hits(origin, directions, tfar)
        face[hit], t[hit] = face_hit, t_hit
        return face, t

    def hits(
        self, origin: np.ndarray, directions: np.ndarray, tfar: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`first_hit` for the rays that hit only: (ray index, face, t, directions (3, M)) of each hit."""
        n = directions.shape[1]
        if self.empty or n == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros((3, 0))
        origin = np.asarray(origin, dtype=np.float64)
        single = origin.ndim == 1
        origin32 = (origin - self.anchor).astype(np.float32) if single else (origin.T - self.anchor).astype(np.float32)
        directions32 = directions.T.astype(np.float32)  # (N, 3) view order is all Embree's loop needs
        far = None if tfar is None else np.asarray(tfar, dtype=np.float32)
        found = np.empty(n, dtype=np.int32)
        for lo in range(0, n, _CHUNK):
            d = directions32[lo : lo + _CHUNK]
            o = _repeated(origin32, len(d)) if single else origin32[lo : lo + _CHUNK]
            if far is None:
                found[lo : lo + len(d)] = self._embree.run(o, d)
            else:
                found[lo : lo + len(d)] = self._embree.run(o, d, dists=far[lo : lo + _CHUNK].copy())

        # float64 ray parameter on the found face's plane: t = n . (v0 - o) / (n . d)
        hit = np.flatnonzero(found >= 0)
        f = found[hit].astype(np.int64)
        nx, ny, nz = (c[f] for c in self._normals)
        d_hit = gather(directions, hit)
        dx, dy, dz = d_hit
        if single and len(f) > len(self.faces):  # many hits: n . (v0 - o) once per face, then gathered
            (ox, oy, oz), (ax, ay, az), (vx, vy, vz) = origin, self._normals, self._v0
            num = (ax * (vx - ox) + ay * (vy - oy) + az * (vz - oz))[f]  # bit for bit the per-hit formula
        else:
            ox, oy, oz = origin if single else gather(origin, hit)
            num = nx * (self._v0[0][f] - ox) + ny * (self._v0[1][f] - oy) + nz * (self._v0[2][f] - oz)
        den = nx * dx
        den += ny * dy
        den += nz * dz
        with np.errstate(divide="ignore", invalid="ignore"):  # parallel or degenerate: not a hit
            t_hit = np.divide(num, den, out=den)
        ok = np.isfinite(t_hit)
        if not ok.all():
            hit, f, t_hit, d_hit = hit[ok], f[ok], t_hit[ok], d_hit[:, ok]
        return hit, f, t_hit, d_hit

    def normals(self, face: np.ndarray, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(3, N) unit world normals where rays (origin (3,) or (3, N), directions (3, N)) hit ``face``:
        vertex-normal interpolation on smooth objects (barycentric weights by float64 Moller-Trumbore),
        else the face normal."""
        n = gather(self._normals, face)
        smooth = np.flatnonzero(self.smooth_of_obj[self.face_obj[face]])
        if len(smooth):
            fs = face[smooth]
            o = origin if origin.ndim == 1 else gather(origin, smooth)
            _, b1, b2 = intersect_triangles(
                o, gather(directions, smooth), gather(self._v0, fs), gather(self._e1, fs), gather(self._e2, fs)
            )
            b0 = 1.0 - b1 - b2
            c0, c1, c2 = self.faces[fs].T
            interp = np.stack([b0 * vn[c0] + b1 * vn[c1] + b2 * vn[c2] for vn in self._vertex_normals])
            length = np.sqrt(np.einsum("ij,ij->j", interp, interp))
            good = np.flatnonzero(length > 1e-12)  # degenerate interpolation: keep the face normal
            n[:, smooth[good]] = interp[:, good] / length[good]
        return n


class _GeometryCache:
    """Frame geometry for one render() call, reusing builds across frames with identical poses and
    visibility. ``get(frame, include)`` builds a subset of the objects (flow's successor look-up)."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.device = rtcore.EmbreeDevice()  # one for all builds of this render() call
        self._by_frame: dict[tuple[int, bytes | None], _FrameGeometry] = {}
        self._poses: dict[int, np.ndarray] = {}
        self._visible: dict[int, np.ndarray] = {}

    def object_poses(self, frame: int) -> np.ndarray:
        if frame not in self._poses:
            poses = [o.poses[frame] for o in self.scene.objects]
            self._poses[frame] = np.stack(poses) if poses else np.zeros((0, 4, 4))
        return self._poses[frame]

    def visible(self, frame: int) -> np.ndarray:
        if frame not in self._visible:
            self._visible[frame] = visibility(self.scene, frame)
        return self._visible[frame]

    def get(self, frame: int, include: np.ndarray | None = None) -> _FrameGeometry:
        mask = self.visible(frame) if include is None else np.asarray(include, dtype=bool)
        key = (frame, mask.tobytes())
        if key not in self._by_frame:
            poses = self.object_poses(frame)
            for (other, other_mask), geometry in self._by_frame.items():
                if other_mask == key[1] and np.array_equal(self._poses[other], poses):
                    self._by_frame[key] = geometry
                    break
            else:
                self._by_frame[key] = (
                    _FrameGeometry(self.scene, frame, self.device)
                    if include is None
                    else _FrameGeometry(self.scene, frame, self.device, include=mask)
                )
        return self._by_frame[key]

    def keep(self, frames: range) -> None:
        """Drop every cached frame outside ``frames``."""
        for key in [k for k in self._by_frame if k[0] not in frames]:
            del self._by_frame[key]
        for frame in [f for f in self._poses if f not in frames]:
            self._poses.pop(frame, None)
            self._visible.pop(frame, None)


def pixel_rays(camera: Camera, K: np.ndarray | None = None) -> np.ndarray:
    """(H*W, 3) camera-frame pinhole rays K^-1 [j+0.5, i+0.5, 1] through the pixel centres, row-major."""
    jj, ii = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
    pix = np.stack([jj.ravel(), ii.ravel(), np.ones(jj.size)], axis=1)
    return pix @ np.linalg.inv(camera.K if K is None else K).T


def camera_rays(camera: Camera, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame (origins, directions, valid) through every pixel centre at ``frame``, row-major.

    Pinhole directions are ``K^-1 [u, v, 1]`` (z = 1, so the ray parameter is depth); other models
    follow :func:`worldgen.camera_models.unproject`.
    """
    if camera.model == "pinhole":
        rays = pixel_rays(camera, camera.intrinsics(frame))
        return np.zeros_like(rays), rays, np.ones(len(rays), dtype=bool)
    return unproject(
        camera.model, camera.intrinsics(frame), pixel_centres(camera.width, camera.height), camera.max_angle
    )


class _Successor:
    """How points of frame f reach frame g: the rigid motions, and the fragments that carry the
    points of objects gone at g.

    A point on an object that is gone at g (``visible[g]`` false, e.g. an intact object at the
    break frame) is carried by the child (``parent`` = its name) visible at g whose frame-f surface
    passes through it: fragments tile their parent, so the parent's surface point is a point of one
    fragment, and that fragment's motion is the point's true motion. Without such a child it keeps
    its own motion but must land on a surface of frame g (``exact``), since its own object is not
    there to be hit.
    """

    def __init__(self, scene: Scene, cache: _GeometryCache, f: int, g: int):
        self.g = g
        poses_f, poses_g = cache.object_poses(f), cache.object_poses(g)
        self.motions = motion_transforms(poses_f, poses_g)
        self.still = still_objects(poses_f, poses_g)
        self.geometry = cache.get(g)
        self.visible_g = cache.visible(g)
        gone = cache.visible(f) & ~self.visible_g
        names = [o.name for o in scene.objects]
        self.parent_of = np.array(
            [names.index(o.parent) if o.parent in names else -1 for o in scene.objects], dtype=np.int64
        )
        children = (self.parent_of >= 0) & self.visible_g & np.isin(self.parent_of, np.flatnonzero(gone))
        self.children = cache.get(f, children) if children.any() else None  # built now, not inside a block

    def movers(
        self, obj: np.ndarray, origin: np.ndarray, directions: np.ndarray, t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """(object index whose motion carries each hit point, ``exact`` mask or None) for hits on
        objects ``obj`` along primary rays (origin (3,) or (3, N), directions (3, N)) at parameters t."""
        gone = ~self.visible_g[obj]
        if not gone.any():
            return obj, None
        mover, exact = obj.copy(), gone.copy()
        idx = np.flatnonzero(gone)
        if self.children is not None:
            o = origin if origin.ndim == 1 else gather(origin, idx)
            d = gather(directions, idx)
            face, t_child = self.children.first_hit(o, d)
            child = np.where(face >= 0, self.children.face_obj[np.maximum(face, 0)], -1)
            tol = EXACT_OCCLUSION_REL_TOL * t[idx] + EXACT_OCCLUSION_ABS_TOL / np.sqrt(np.einsum("ij,ij->j", d, d))
            same = (face >= 0) & (np.abs(t_child - t[idx]) <= tol) & (self.parent_of[np.maximum(child, 0)] == obj[idx])
            mover[idx[same]] = child[same]
            exact[idx[same]] = False
        return mover, exact


class RaycastRenderer:
    """Exact GT renderer: one float64-refined Embree ray per pixel centre (see module docstring)."""

    name = "raycast"

    def __init__(self, boundary_depth_jump: float = 0.05, threads: int = 1, textures: str = "none"):
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        if textures not in TEXTURE_MODES:
            raise ValueError(f"textures must be one of {TEXTURE_MODES}, got {textures!r}")
        self.boundary_depth_jump = float(boundary_depth_jump)
        self.threads = int(threads)
        self.textures = textures

    def render(self, scene: Scene, camera: int, modalities: set[str] | frozenset[str]) -> list[dict[str, np.ndarray]]:
        """One dict per frame (len == scene.frames) holding exactly the requested modalities
        (plus the *_valid masks that go with flow). Raises ValueError on an unknown modality.
        """
        modalities = frozenset(modalities)
        unknown = modalities - set(MODALITIES)
        if unknown:
            raise ValueError(f"unknown modalities {sorted(unknown)}; known: {MODALITIES}")
        cam = scene.cameras[camera]
        rays = _component_first(camera_rays(cam, 0)) if cam.K_frames is None else None  # else per frame
        centres = np.ascontiguousarray(pixel_centres(cam.width, cam.height).T)
        out = []
        with contextlib.ExitStack() as stack:
            pool = stack.enter_context(ThreadPoolExecutor(self.threads)) if self.threads > 1 else None
            cache = _GeometryCache(scene)
            for f in range(scene.frames):
                lo = f - 1 if "flow_bw" in modalities else f
                cache.keep(range(lo, f + 2))
                if not modalities:
                    out.append({})
                    continue
                frame = _Frame(
                    scene,
                    cam,
                    f,
                    modalities,
                    cache,
                    rays if rays is not None else _component_first(camera_rays(cam, f)),
                    centres,
                    self.textures,
                )
                blocks = range(0, cam.width * cam.height, _CHUNK)
                if pool is None or len(blocks) == 1:
                    for block in blocks:
                        frame.render_block(block)
                else:  # blocks write disjoint pixels: the result does not depend on the order
                    list(pool.map(frame.render_block, blocks))
                out.append(frame.result(self.boundary_depth_jump))
        return out


class _Frame:
    """One frame's outputs, filled block by block of pixels (every pixel is independent of the others
    until the boundary, which is computed from the whole depth and instance images at the end)."""

    def __init__(
        self,
        scene: Scene,
        cam: Camera,
        f: int,
        modalities: frozenset[str],
        cache: _GeometryCache,
        camera_frame_rays: tuple[np.ndarray, np.ndarray, np.ndarray],
        pixel_centres_t: np.ndarray,
        textures: str = "none",
    ):
        self.scene, self.cam, self.modalities, self.f, self.textures = scene, cam, modalities, f, textures
        self.ray_origins, self.rays, self.ray_valid = camera_frame_rays  # (3, H*W), (3, H*W), (H*W,)
        self.pixel_centres = pixel_centres_t  # (2, H*W): u = j + 0.5, v = i + 0.5
        pose = cam.poses[f]
        self.R, self.centre = pose[:3, :3], pose[:3, 3]
        self.geometry = cache.get(f)  # built here, before any block runs
        self.flows = {
            key: _Successor(scene, cache, f, g)
            for key, g in (("flow_fw", f + 1), ("flow_bw", f - 1))
            if key in modalities and 0 <= g < scene.frames
        }
        self.semantic_of_obj = np.array([o.semantic_class for o in scene.objects], dtype=np.uint32)
        n = cam.width * cam.height
        m = modalities
        self.out: dict[str, np.ndarray] = {}
        if "depth" in m:
            self.out["depth"] = np.full(n, np.inf, dtype=np.float32)
        if "boundary" in m:
            self.depth64 = np.full(n, np.inf)
        if "normals" in m:
            self.out["normals"] = np.zeros((n, 3), dtype=np.float32)
        if "rgb" in m:
            self.out["rgb"] = np.tile(np.asarray(scene.background_color, dtype=np.float32), (n, 1))
        if {"instance", "boundary"} & m:
            self.out["instance"] = np.zeros(n, dtype=np.uint32)
        if "semantic" in m:
            self.out["semantic"] = np.zeros(n, dtype=np.uint32)
        for key in ("flow_fw", "flow_bw"):
            if key in m:
                self.out[key] = np.zeros((n, 2), dtype=np.float32)
                self.out[key + "_valid"] = np.zeros(n, dtype=bool)

    def render_block(self, lo: int) -> None:
        """Every modality of pixels ``lo .. lo + _CHUNK`` (row-major)."""
        cam, out, m = self.cam, self.out, self.modalities
        hi = min(lo + _CHUNK, cam.width * cam.height)
        rays, ray_origins, ray_valid = self.rays[:, lo:hi], self.ray_origins[:, lo:hi], self.ray_valid[lo:hi]
        directions = self.R @ rays  # world-space pixel rays; for a pinhole t is then camera-frame z
        origin = self.centre if cam.model != "orthographic" else self.R @ ray_origins + self.centre[:, None]
        if ray_valid.all():
            hit, hit_face, t_hit, d_hit = self.geometry.hits(origin, directions)
        else:  # pixels outside a fisheye's image circle cast nothing (only central models have such pixels)
            cast = np.flatnonzero(ray_valid)
            hit, hit_face, t_hit, d_hit = self.geometry.hits(origin, gather(directions, cast))
            hit = cast[hit]
        if not len(hit):
            return
        o_hit = origin if origin.ndim == 1 else gather(origin, hit)
        obj = self.geometry.face_obj[hit_face]
        pixel = hit + lo

        if cam.model in RANGE_DEPTH:  # distance from the centre (unit directions: t itself)
            r = gather(rays, hit)
            depth = t_hit * np.sqrt(np.einsum("ij,ij->j", r, r))
        else:  # camera-frame z of o + t d (pinhole: o = 0, d_z = 1; orthographic: o_z = 0, d = +z)
            depth = t_hit * rays[2][hit] + ray_origins[2][hit]
        if "depth" in m:
            out["depth"][pixel] = depth
        if "boundary" in m:
            self.depth64[pixel] = depth
        if {"normals", "rgb"} & m:
            n_world = self.geometry.normals(hit_face, o_hit, d_hit)
            n_world *= np.where(np.einsum("ij,ij->j", n_world, d_hit) > 0, -1.0, 1.0)  # face the camera
            if "normals" in m:
                for column, values in zip(out["normals"].T, self.R.T @ n_world):  # R^T n
                    column[pixel] = values
            if "rgb" in m:
                base = None if self.textures == "none" else self._albedo(hit_face, obj, o_hit, d_hit, t_hit, n_world)
                for column, values in zip(out["rgb"].T, _shade(self.scene, obj, n_world, base)):
                    column[pixel] = values
        if "instance" in out:
            out["instance"][pixel] = self.geometry.face_instance[hit_face]
        if "semantic" in m:
            out["semantic"][pixel] = self.semantic_of_obj[obj]

        points = o_hit.reshape(3, -1) + t_hit * d_hit if self.flows else None
        for key, successor in self.flows.items():
            mover, exact = successor.movers(obj, o_hit, d_hit, t_hit)
            g = successor.g
            uv, ok = reproject(
                points,
                mover,
                successor.motions,
                cam.poses[g],
                cam.intrinsics(g),
                cam.width,
                cam.height,
                successor.geometry,
                cam.model,
                cam.max_angle,
                exact,
                successor.still,
            )
            seen = pixel[ok]
            flow = out[key]
            flow[:, 0][seen] = uv[:, 0][ok] - self.pixel_centres[0][seen]
            flow[:, 1][seen] = uv[:, 1][ok] - self.pixel_centres[1][seen]
            out[key + "_valid"][seen] = True

    def _albedo(
        self,
        face: np.ndarray,
        obj: np.ndarray,
        o_hit: np.ndarray,
        d_hit: np.ndarray,
        t_hit: np.ndarray,
        n_world: np.ndarray,
    ) -> np.ndarray:
        """(3, N) textured albedo of the hits (:mod:`worldgen.renderers.texture`), with each hit's pixel
        footprint (depth / focal length for a pinhole, distance / focal length for the other central models,
        widened by 1/sqrt(cos) of the incidence; orthographic: none)."""
        g = self.geometry
        _, b1, b2 = intersect_triangles(o_hit, d_hit, gather(g._v0, face), gather(g._e1, face), gather(g._e2, face))
        points = o_hit.reshape(3, -1) + t_hit * d_hit
        footprint = None
        if self.cam.model != "orthographic":
            length = np.sqrt(np.einsum("ij,ij->j", d_hit, d_hit))
            cos = np.abs(np.einsum("ij,ij->j", n_world, d_hit)) / np.maximum(length, 1e-300)
            reach = t_hit if self.cam.model == "pinhole" else t_hit * length  # pinhole: d_z = 1, t is depth
            footprint = reach / float(self.cam.intrinsics(self.f)[0, 0]) / np.sqrt(np.maximum(cos, 0.05))
        return texture.albedo(
            self.scene, self.textures, obj, face - g.face_start[obj], b1, b2, points, self.f, footprint
        )

    def result(self, boundary_depth_jump: float) -> dict[str, np.ndarray]:
        H, W = self.cam.height, self.cam.width
        result = {}
        for key, value in self.out.items():
            if key != "instance" or "instance" in self.modalities:
                result[key] = value.reshape((H, W) + value.shape[1:])
        if "boundary" in self.modalities:
            result["boundary"] = occlusion_boundary(
                self.out["instance"].reshape(H, W), self.depth64.reshape(H, W), boundary_depth_jump
            )
        return result


def _shade(scene: Scene, obj: np.ndarray, n_world: np.ndarray, albedo: np.ndarray | None = None) -> np.ndarray:
    """(3, N) Lambert preview colour of hits on objects ``obj`` with normals ``n_world`` (3, N): suns
    (power 3 = full strength) + ambient, times base colour (or ``albedo`` (3, N), the textured one).

    Point lights are ignored: this is a preview, the path tracer does real lighting.
    """
    light = np.full(n_world.shape, AMBIENT)
    for lamp in scene.lights:
        if lamp.kind != "sun":
            continue
        to_light = -np.asarray(lamp.direction, dtype=np.float64)
        norm = np.linalg.norm(to_light)
        if norm == 0:
            continue
        cosine = np.clip((to_light / norm) @ n_world, 0.0, None)
        light += (np.asarray(lamp.color, dtype=np.float64) * lamp.power / SUN_REFERENCE_POWER)[:, None] * cosine
    if albedo is None:
        base = np.array([o.material.base_color for o in scene.objects], dtype=np.float64).reshape(-1, 3)
        rgb = gather(np.ascontiguousarray(base.T), obj)
    else:
        rgb = albedo
    rgb *= light
    return np.minimum(np.maximum(rgb, 0.0, out=rgb), 1.0, out=rgb)


def _component_first(rays: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera rays (origins (N, 3), directions (N, 3), valid) as (3, N), (3, N), valid."""
    origins, directions, valid = rays
    return np.ascontiguousarray(origins.T), np.ascontiguousarray(directions.T), valid
