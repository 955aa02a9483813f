"""Exact ground truth by ray casting with Embree (trimesh + embreex).

Why a second renderer: the path tracer gives photoreal RGB, but its depth, normals, ids and
especially its motion vectors are sampled, filtered and approximate. Ground truth must not inherit
that. This renderer is an independent, deterministic path that computes every geometric modality
exactly for the scene model, one ray through each pixel centre:

- Embree (float32) only *finds* the first triangle along each ray; every hit is then re-intersected
  with that triangle's world vertices in float64 (Moller-Trumbore), so depth and hit points are
  exact for the mesh to ~1e-12 relative.
- Flow is an exact rigid reprojection of the hit point to the neighbouring frame (object and camera
  motion, no small-motion formula), with an occlusion test by casting into that frame's scene
  (see :mod:`worldgen.renderers.flow`).
- RGB is only a simple Lambert preview (sun lights + ambient, no shadows).
- An object with ``visible[f] == False`` is left out of frame f's geometry (not hit, not an occluder).

Per ``render()`` call, each frame's world-space geometry (all objects concatenated, with a
face-to-object map and one Embree scene) is built once and shared by frames f-1, f and f+1; frames
whose object poses are identical (static scenes) share one build. Rays are cast in chunks; with
``threads > 1`` the chunks run on a thread pool owned by that ``render()`` call (embreex releases
the GIL). The default is one thread: a Dask worker pool already runs one process per core.
Results do not depend on chunking or threads.
"""

from __future__ import annotations

import contextlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from worldgen.camera_models import RANGE_DEPTH, pixel_centres, unproject
from worldgen.renderers.flow import OCCLUSION_ABS_TOL, OCCLUSION_REL_TOL, motion_transforms, reproject
from worldgen.scene import Camera, Scene
from worldgen.transforms import transform_points

MODALITIES = ("rgb", "depth", "normals", "instance", "semantic", "flow_fw", "flow_bw", "boundary")

AMBIENT = 0.25
SUN_REFERENCE_POWER = 3.0  # a sun of this power gives a Lambert factor of 1 head-on


def intersect_triangles(
    origin: np.ndarray, directions: np.ndarray, v0: np.ndarray, e1: np.ndarray, e2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moller-Trumbore in float64, one triangle per ray (its supporting plane: no bounds test).

    Args:
        origin: (3,) or (N, 3) ray origins; directions: (N, 3), need not be unit.
        v0, e1, e2: (3, N) component-first first vertex and edges ``v1 - v0``, ``v2 - v0``.

    Returns:
        ``t`` (N,) ray parameter in units of ``|direction|`` (inf where the ray is parallel to the
        plane) and barycentric coordinates ``b1``, ``b2`` (weights of v1 and v2).
    """
    dx, dy, dz = directions.T
    ox, oy, oz = np.asarray(origin, dtype=np.float64).T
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


_CHUNK = 1 << 16  # rays per Embree query


def visibility(scene: Scene, frame: int) -> np.ndarray:
    """(n_objects,) bool: which objects are part of ``frame``'s scene (``SceneObject.visible``)."""
    return np.array([o.visible_at(frame) for o in scene.objects], dtype=bool)


class _FrameGeometry:
    """The objects of one frame (those in ``include``, default: the visible ones) in world space,
    concatenated, with an Embree scene over them."""

    def __init__(self, scene: Scene, frame: int, pool: ThreadPoolExecutor | None = None,
                 include: np.ndarray | None = None):
        self._pool = pool
        include = visibility(scene, frame) if include is None else include
        vertices, faces, face_obj, vertex_normals = [], [], [], []
        offset = 0
        for k, obj in enumerate(scene.objects):
            mesh = obj.mesh
            if len(mesh.faces) == 0 or not include[k]:
                continue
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
        self.vertex_normals = np.concatenate(vertex_normals) if vertex_normals else np.zeros((0, 3))
        instance_of_obj = np.array([o.instance_id for o in scene.objects], dtype=np.int64)
        self.face_instance = instance_of_obj[self.face_obj] if len(instance_of_obj) else np.zeros(0, np.int64)
        self.smooth_of_obj = np.array([o.smooth for o in scene.objects], dtype=bool)
        # per-face float64 data, component-first for fast gathers
        tri = self.vertices[self.faces]
        self._v0 = np.ascontiguousarray(tri[:, 0].T)
        self._e1 = np.ascontiguousarray((tri[:, 1] - tri[:, 0]).T)
        self._e2 = np.ascontiguousarray((tri[:, 2] - tri[:, 0]).T)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        self.face_normals = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
        self._intersector = None
        if not self.empty:
            mesh = trimesh.Trimesh(self.vertices, self.faces, process=False, validate=False)
            self._intersector = RayMeshIntersector(mesh)
            # one query builds the Embree scene now, before the thread pool shares it
            self._intersector.intersects_first(self.vertices[:1] - 1.0, np.ones((1, 3)))

    def cast(self, origin: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hit along each ray: Embree finds the triangle, float64 Moller-Trumbore gives the point.

        Args:
            origin: (3,) or (N, 3); directions: (N, 3), need not be unit.

        Returns:
            ``face`` (N,) int64 (-1 on a miss), ``t`` (N,) float64 in units of ``|direction|``
            (inf on a miss), barycentric weights (N, 3) of the face's vertices (zeros on a miss).
        """
        n = len(directions)
        face = np.full(n, -1, dtype=np.int64)
        t = np.full(n, np.inf)
        bary = np.zeros((n, 3))
        if self.empty or n == 0:
            return face, t, bary
        origin = np.asarray(origin, dtype=np.float64)
        directions = np.asarray(directions, dtype=np.float64)

        def run(lo: int) -> None:
            d = directions[lo : lo + _CHUNK]
            o = origin if origin.ndim == 1 else origin[lo : lo + _CHUNK]
            found = np.asarray(self._intersector.intersects_first(np.broadcast_to(o, d.shape), d), dtype=np.int64)
            idx = np.flatnonzero(found >= 0)
            hit_face = found[idx]
            t_hit, b1, b2 = intersect_triangles(
                o if o.ndim == 1 else o[idx],
                d[idx],
                self._v0[:, hit_face],
                self._e1[:, hit_face],
                self._e2[:, hit_face],
            )
            keep = np.isfinite(t_hit)  # float64 says parallel: not a hit
            idx = idx[keep] + lo
            face[idx], t[idx] = hit_face[keep], t_hit[keep]
            bary[idx, 1], bary[idx, 2] = b1[keep], b2[keep]
            bary[idx, 0] = 1.0 - b1[keep] - b2[keep]

        starts = range(0, n, _CHUNK)
        if self._pool is None or len(starts) == 1:
            for lo in starts:
                run(lo)
        else:
            list(self._pool.map(run, starts))
        return face, t, bary

    def normals(self, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """(N, 3) unit world normals at hits: vertex-normal interpolation on smooth objects, else faces."""
        n = self.face_normals[face]
        smooth = self.smooth_of_obj[self.face_obj[face]]
        if smooth.any():
            vn = self.vertex_normals[self.faces[face[smooth]]]  # (S, 3, 3)
            interp = np.einsum("sk,skj->sj", bary[smooth], vn)
            length = np.linalg.norm(interp, axis=1, keepdims=True)
            good = length[:, 0] > 1e-12  # degenerate interpolation: keep the face normal
            sub = n[smooth]
            sub[good] = interp[good] / length[good]
            n[smooth] = sub
        return n


class _GeometryCache:
    """Frame geometry for one render() call, reusing builds across frames with identical poses and
    visibility. ``get(frame, include)`` builds a subset of the objects (flow's successor look-up)."""

    def __init__(self, scene: Scene, pool: ThreadPoolExecutor | None = None):
        self.scene = scene
        self.pool = pool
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
                self._by_frame[key] = (_FrameGeometry(self.scene, frame, self.pool) if include is None
                                       else _FrameGeometry(self.scene, frame, self.pool, include=mask))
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
    return unproject(camera.model, camera.intrinsics(frame), pixel_centres(camera.width, camera.height),
                     camera.max_angle)


def _movers(scene: Scene, cache: _GeometryCache, f: int, g: int, obj: np.ndarray, origin: np.ndarray,
            directions: np.ndarray, t: np.ndarray, hit: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Which object's motion carries each hit point from frame f to g, and which points must land on a surface.

    A point on an object that is gone at g (``visible[g]`` false, e.g. an intact object at the
    break frame) is carried by the child (``parent`` = its name) visible at g whose frame-f surface
    passes through it: fragments tile their parent, so the parent's surface point is a point of one
    fragment, and that fragment's motion is the point's true motion. Without such a child it keeps
    its own motion but must land on a surface of frame g (``exact``), since its own object is not
    there to be hit. Returns (object index per point, ``exact`` mask or None).
    """
    visible_g = cache.visible(g)
    gone = ~visible_g[obj]
    if not gone.any():
        return obj, None
    mover, exact = obj.copy(), gone.copy()
    names = [o.name for o in scene.objects]
    parent_of = np.array([names.index(o.parent) if o.parent in names else -1 for o in scene.objects], dtype=np.int64)
    children = (parent_of >= 0) & visible_g & np.isin(parent_of, np.unique(obj[gone]))
    idx = np.flatnonzero(gone)
    if children.any():
        geometry = cache.get(f, children)
        o = origin if np.ndim(origin) == 1 else origin[hit[idx]]
        face, t_child, _ = geometry.cast(o, directions[idx])
        child = np.where(face >= 0, geometry.face_obj[np.maximum(face, 0)], -1)
        tol = OCCLUSION_REL_TOL * t[idx] + OCCLUSION_ABS_TOL / np.linalg.norm(directions[idx], axis=1)
        same = (face >= 0) & (np.abs(t_child - t[idx]) <= tol) & (parent_of[np.maximum(child, 0)] == obj[idx])
        mover[idx[same]] = child[same]
        exact[idx[same]] = False
    return mover, exact


def occlusion_boundary(instance: np.ndarray, depth: np.ndarray, depth_jump: float) -> np.ndarray:
    """Pixels whose 4-neighbour has another instance id or a relative depth jump > ``depth_jump``."""
    boundary = np.zeros(instance.shape, dtype=bool)
    finite = np.isfinite(depth)
    z = np.where(finite, depth, 0.0)
    for axis in (0, 1):
        a = [slice(None), slice(None)]
        b = [slice(None), slice(None)]
        a[axis], b[axis] = slice(None, -1), slice(1, None)
        a, b = tuple(a), tuple(b)
        edge = instance[a] != instance[b]
        both = finite[a] & finite[b]
        edge |= both & (np.abs(z[a] - z[b]) > depth_jump * np.minimum(z[a], z[b]))
        boundary[a] |= edge
        boundary[b] |= edge
    return boundary


class RaycastRenderer:
    """Exact GT renderer: one float64-refined Embree ray per pixel centre (see module docstring)."""

    name = "raycast"

    def __init__(self, boundary_depth_jump: float = 0.05, threads: int = 1):
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.boundary_depth_jump = float(boundary_depth_jump)
        self.threads = int(threads)

    def render(self, scene: Scene, camera: int, modalities: set[str] | frozenset[str]) -> list[dict[str, np.ndarray]]:
        """One dict per frame (len == scene.frames) holding exactly the requested modalities
        (plus the *_valid masks that go with flow). Raises ValueError on an unknown modality.
        """
        modalities = frozenset(modalities)
        unknown = modalities - set(MODALITIES)
        if unknown:
            raise ValueError(f"unknown modalities {sorted(unknown)}; known: {MODALITIES}")
        cam = scene.cameras[camera]
        rays = camera_rays(cam, 0) if cam.K_frames is None else None  # else per frame
        out = []
        with contextlib.ExitStack() as stack:
            pool = stack.enter_context(ThreadPoolExecutor(self.threads)) if self.threads > 1 else None
            cache = _GeometryCache(scene, pool)
            for f in range(scene.frames):
                lo = f - 1 if "flow_bw" in modalities else f
                cache.keep(range(lo, f + 2))
                frame_rays = rays if rays is not None else camera_rays(cam, f)
                out.append(self._render_frame(scene, cam, f, modalities, cache, frame_rays) if modalities else {})
        return out

    def _render_frame(
        self, scene: Scene, cam: Camera, f: int, modalities: frozenset[str], cache: _GeometryCache,
        camera_frame_rays: tuple[np.ndarray, np.ndarray, np.ndarray],
    ) -> dict[str, np.ndarray]:
        H, W = cam.height, cam.width
        pose = cam.poses[f]
        R, centre = pose[:3, :3], pose[:3, 3]
        geometry = cache.get(f)
        ray_origins, rays, ray_valid = camera_frame_rays
        directions = rays @ R.T  # world-space pixel rays; for a pinhole t is then camera-frame z
        origin = centre if cam.model != "orthographic" else ray_origins @ R.T + centre
        if ray_valid.all():
            face, t, bary = geometry.cast(origin, directions)
        else:  # pixels outside a fisheye's image circle cast nothing
            face, t, bary = np.full(H * W, -1, dtype=np.int64), np.full(H * W, np.inf), np.zeros((H * W, 3))
            cast = np.flatnonzero(ray_valid)
            face[cast], t[cast], bary[cast] = geometry.cast(origin, directions[cast])
        hit = np.flatnonzero(face >= 0)
        hit_face = face[hit]
        obj = geometry.face_obj[hit_face]
        result: dict[str, np.ndarray] = {}

        depth = np.full(H * W, np.inf)
        if cam.model in RANGE_DEPTH:  # distance from the centre (unit directions: t itself)
            depth[hit] = t[hit] * np.linalg.norm(rays[hit], axis=1)
        else:  # camera-frame z of o + t d (pinhole: o = 0, d_z = 1; orthographic: o_z = 0, d = +z)
            depth[hit] = t[hit] * rays[hit, 2] + ray_origins[hit, 2]
        if "depth" in modalities:
            result["depth"] = depth.reshape(H, W).astype(np.float32)

        if {"normals", "rgb"} & modalities:
            n_world = geometry.normals(hit_face, bary[hit])
            n_cam = n_world @ R  # R^T n
            flip = np.einsum("ij,ij->i", n_cam, rays[hit]) > 0
            n_cam[flip] *= -1.0
            n_world[flip] *= -1.0
            if "normals" in modalities:
                normals = np.zeros((H * W, 3))
                normals[hit] = n_cam
                result["normals"] = normals.reshape(H, W, 3).astype(np.float32)
            if "rgb" in modalities:
                result["rgb"] = self._shade(scene, hit, obj, n_world, H * W).reshape(H, W, 3)

        instance = np.zeros(H * W, dtype=np.uint32)
        if {"instance", "boundary"} & modalities:
            instance[hit] = geometry.face_instance[hit_face]
            if "instance" in modalities:
                result["instance"] = instance.reshape(H, W)
        if "semantic" in modalities:
            semantic = np.zeros(H * W, dtype=np.uint32)
            semantic[hit] = np.array([o.semantic_class for o in scene.objects], dtype=np.uint32)[obj]
            result["semantic"] = semantic.reshape(H, W)
        if "boundary" in modalities:
            result["boundary"] = occlusion_boundary(
                instance.reshape(H, W), depth.reshape(H, W), self.boundary_depth_jump
            )

        points = pix = None
        for key, g in (("flow_fw", f + 1), ("flow_bw", f - 1)):
            if key not in modalities:
                continue
            flow = np.zeros((H * W, 2))
            valid = np.zeros(H * W, dtype=bool)
            if 0 <= g < scene.frames and len(hit):
                if points is None:
                    o = origin if np.ndim(origin) == 1 else origin[hit]
                    points = o + t[hit, None] * directions[hit]
                    pix = np.stack([hit % W + 0.5, hit // W + 0.5], axis=1)
                motions = motion_transforms(cache.object_poses(f), cache.object_poses(g))
                mover, exact = _movers(scene, cache, f, g, obj, origin, directions[hit], t[hit], hit)
                uv, ok = reproject(
                    points,
                    mover,
                    motions,
                    cam.poses[g],
                    cam.intrinsics(g),
                    W,
                    H,
                    cache.get(g),
                    cam.model,
                    cam.max_angle,
                    exact,
                )
                flow[hit[ok]] = uv[ok] - pix[ok]
                valid[hit[ok]] = True
            result[key] = flow.reshape(H, W, 2).astype(np.float32)
            result[key + "_valid"] = valid.reshape(H, W)
        return result

    @staticmethod
    def _shade(scene: Scene, hit: np.ndarray, obj: np.ndarray, n_world: np.ndarray, n_pixels: int) -> np.ndarray:
        """Lambert preview: suns (power 3 = full strength) + ambient, times base colour; background colour.

        Point lights are ignored: this is a preview, the path tracer does real lighting.
        """
        light = np.full((len(hit), 3), AMBIENT)
        for lamp in scene.lights:
            if lamp.kind != "sun":
                continue
            to_light = -np.asarray(lamp.direction, dtype=np.float64)
            norm = np.linalg.norm(to_light)
            if norm == 0:
                continue
            cosine = np.clip(n_world @ (to_light / norm), 0.0, None)
            light += cosine[:, None] * (np.asarray(lamp.color, dtype=np.float64) * lamp.power / SUN_REFERENCE_POWER)
        base = np.array([o.material.base_color for o in scene.objects], dtype=np.float64).reshape(-1, 3)
        rgb = np.empty((n_pixels, 3), dtype=np.float32)
        rgb[:] = np.asarray(scene.background_color, dtype=np.float32)
        rgb[hit] = np.clip(base[obj] * light, 0.0, 1.0)
        return rgb
