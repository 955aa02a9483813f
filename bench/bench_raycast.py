"""Exact ground-truth speed: the ray-cast renderer vs one bare embreex cast of the same primary rays.

    python bench/bench_raycast.py [--resolution 640x480] [--repeats 5] [--scene 0]

Prints, measured in this process on one scene of the shipped pile spec (scenespecs/pile.toml),
every modality on, one thread:

- bare cast: per frame, what a minimal embreex script does: move every visible object's vertices
  to world space, build an ``EmbreeScene`` over them (rebuilt per frame), cast the frame's primary
  rays (one per pixel centre) and get the first triangle of each;
- exact GT: ``RaycastRenderer().render`` per frame (float64 depth, normals, ids, boundary, Lambert
  RGB, forward and backward flow with their occlusion casts);
- ratio = exact GT per frame / bare cast per frame (issue 11's target: <= 4). Exact GT needs about
  three casts (primary, forward and backward occlusion), so ~3 is the floor of this design.

One core: BLAS is held to one thread (as Dask's workers do), and both sides are timed by the wall
clock and by this process's CPU time (the CPU ratio is the steadier one on a shared machine; Embree
builds its BVH on its own thread pool on both sides alike). The two are timed alternately,
``--repeats`` times each, and medians are reported, so load from other processes hits both sides.
Then the precision checks that the speed must not cost: closed-form depth (tilted plane, rel error)
and flow (translating camera, px) at the same resolution, and a byte-identical rerun.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, before numpy loads
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from embreex import rtcore_scene  # noqa: E402
from embreex.mesh_construction import TriangleMesh  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from worldgen.generators import generate_scene  # noqa: E402
from worldgen.renderers.raycast import MODALITIES, RaycastRenderer, pixel_rays  # noqa: E402
from worldgen.scene import Camera, Material, Scene, SceneObject  # noqa: E402
from worldgen.spec import load_spec  # noqa: E402
from worldgen.transforms import look_at, pose_matrix, transform_points  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def bare_cast(scene: Scene, frame: int, rays: np.ndarray) -> np.ndarray:
    """First triangle along each primary ray of ``frame``, the scene built from scratch: the baseline."""
    vertices, faces, offset = [], [], 0
    for obj in scene.objects:
        if obj.visible_at(frame) and len(obj.mesh.faces):
            vertices.append(transform_points(obj.poses[frame], np.asarray(obj.mesh.vertices)))
            faces.append(np.asarray(obj.mesh.faces) + offset)
            offset += len(obj.mesh.vertices)
    embree = rtcore_scene.EmbreeScene()
    TriangleMesh(embree, np.concatenate(vertices).astype(np.float32), np.concatenate(faces).astype(np.int32))
    pose = scene.cameras[0].poses[frame]
    directions = (rays @ pose[:3, :3].T).astype(np.float32)
    origins = np.broadcast_to(pose[:3, 3].astype(np.float32), directions.shape).copy()
    return embree.run(origins, directions)


def per_frame(fn, frames: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) per frame of ``fn()``."""
    t, c = time.perf_counter(), time.process_time()
    fn()
    return (time.perf_counter() - t) / frames, (time.process_time() - c) / frames


def _plane_scene(width: int, height: int) -> tuple[Scene, np.ndarray, np.ndarray, np.ndarray]:
    """A tilted 60 m plane seen by a rotated camera translating along x (three frames)."""
    f = 0.9 * width
    K = np.array([[f, 0.0, width / 2 + 0.3], [0.0, f, height / 2 - 0.2], [0.0, 0.0, 1.0]])
    rot = Rotation.from_euler("yx", [35.0, -20.0], degrees=True)
    p0 = np.array([0.4, 0.1, 0.2])
    quad = trimesh.Trimesh([[-30, -30, 0], [30, -30, 0], [30, 30, 0], [-30, 30, 0]], [[0, 1, 2], [0, 2, 3]])
    wall = SceneObject("wall", quad, np.repeat(pose_matrix(p0, rot)[None], 3, axis=0), 1, 1, Material("m"))
    eye, target = np.array([0.5, -4.0, 1.2]), np.array([0.3, 0.2, 0.1])
    poses = np.stack([look_at(eye + [0.02 * k, 0, 0], target + [0.02 * k, 0, 0]) for k in range(3)])
    cam = Camera("cam", width, height, K, poses)
    return Scene(0, 0, 24.0, 3, [wall], [cam], class_names=["background", "wall"]), K, p0, rot.apply([0, 0, 1.0])


def precision(width: int, height: int) -> tuple[float, float]:
    """(max relative depth error, max flow error in px) against closed forms on the plane scene."""
    sc, K, p0, n = _plane_scene(width, height)
    cam = sc.cameras[0]
    out = RaycastRenderer().render(sc, 0, {"depth", "flow_fw"})[0]
    rays = pixel_rays(cam).reshape(height, width, 3)
    R0, C0 = cam.poses[0][:3, :3], cam.poses[0][:3, 3]
    d = rays @ R0.T
    t = (n @ (p0 - C0)) / (d @ n)  # camera z: rays have z = 1
    hit = np.isfinite(out["depth"])
    depth_err = np.max(np.abs(out["depth"][hit] - t[hit]) / t[hit])
    X = C0 + t[..., None] * d  # static plane: the point itself at frame 1
    pose1 = cam.poses[1]
    xc = (X - pose1[:3, 3]) @ pose1[:3, :3]
    uv = (xc @ K.T)[..., :2] / (xc @ K.T)[..., 2:3]
    jj, ii = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    expected = uv - np.stack([jj, ii], axis=-1)
    valid = out["flow_fw_valid"]
    flow_err = np.max(np.abs(out["flow_fw"][valid] - expected[valid]))
    assert hit.mean() > 0.5 and valid.mean() > 0.5
    return float(depth_err), float(flow_err)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--resolution", default="640x480")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--scene", type=int, default=0)
    a = p.parse_args()
    w, h = (int(x) for x in a.resolution.split("x"))
    spec = load_spec(ROOT / "scenespecs" / "pile.toml", [f"camera.resolution=[{w},{h}]"])
    scene = generate_scene(spec, a.scene)
    frames = scene.frames
    rays = pixel_rays(scene.cameras[0])
    renderer = RaycastRenderer(boundary_depth_jump=spec.outputs.boundary_depth_jump)
    modalities = set(MODALITIES)

    def bare() -> None:
        for f in range(frames):
            bare_cast(scene, f, rays)

    renderer.render(scene, 0, modalities)  # warm-up: imports, allocator
    bare()
    exact, base = [], []
    for _ in range(a.repeats):
        base.append(per_frame(bare, frames))
        exact.append(per_frame(lambda: renderer.render(scene, 0, modalities), frames))
    (e, e_cpu), (b, b_cpu) = ([statistics.median(x) for x in zip(*runs)] for runs in (exact, base))
    first = renderer.render(scene, 0, modalities)
    again = renderer.render(scene, 0, modalities)
    identical = all(np.array_equal(x[k], y[k]) and x[k].dtype == y[k].dtype for x, y in zip(first, again) for k in x)
    depth_err, flow_err = precision(w, h)
    n_faces = sum(len(o.mesh.faces) for o in scene.objects)
    print(
        f"scene {a.scene} of pile.toml: {len(scene.objects)} objects, {n_faces} faces, {w}x{h}, {frames} frames, "
        f"{a.repeats} alternating repeats (medians)"
    )
    print(f"bare embreex cast : {b * 1000:8.1f} ms/frame wall, {b_cpu * 1000:8.1f} ms/frame CPU")
    print(f"exact GT (all)    : {e * 1000:8.1f} ms/frame wall, {e_cpu * 1000:8.1f} ms/frame CPU")
    print(f"ratio exact / bare = {e / b:.2f} wall, {e_cpu / b_cpu:.2f} CPU   (target <= 4)")
    print(
        f"precision: depth max rel error {depth_err:.1e} (<= 1e-5), flow max error {flow_err:.1e} px (<= 1e-3); "
        f"rerun byte-identical: {identical}"
    )


if __name__ == "__main__":
    main()
