"""Cycles render passes -> WorldGen modalities (pure numpy: no bpy here).

Blender conventions converted (measured in tests/test_cycles.py against the exact ray-cast path):

- ``Depth.Z`` is camera-frame z for perspective and orthographic cameras and the distance from the
  camera for panoramic ones (the same rule as :func:`worldgen.camera_models.depth_of`); background
  is written as 1e10 and becomes +inf.
- Normals come from the ``worldgen_normal`` AOV (NORMAL_AOV): every material writes its
  interpolated geometric normal there, world space, before any bump or relief (Cycles' own
  Normal pass is the BSDF normal, so a bumped brick wall would corrupt the ground truth). It is
  rotated into the OpenCV camera frame and flipped to face the camera.
- ``Vector`` holds (pre − current) in X, Y and (current − post) in Z, W, in raster pixels with y
  up. So ``flow_bw = (X, −Y)`` and ``flow_fw = (−Z, W)`` in our convention (x right, y down).
- Orthographic cameras: Cycles 5.0's Vector pass is wrong for them (tens of pixels where the exact
  flow is 0.3 px: measured), so their flow is reprojected from the Depth and index passes with
  the scene's rigid motions (:func:`flow_valid` with ``flow=None``).
- ``Object Index`` / ``Material Index`` (first sample only, never filtered or averaged) carry the
  instance id as ``id % 32768`` and ``id // 32768``: Blender's pass_index stops at 32767.
"""

from __future__ import annotations

import numpy as np
import OpenEXR

from worldgen.camera_models import depth_of, pixel_centres, points_at_depth, project
from worldgen.transforms import invert

NORMAL_AOV = "worldgen_normal"  # the shader AOV that carries the ground-truth normal
BACKGROUND_DEPTH = 1e9  # Cycles writes 1e10 where a ray escapes
INDEX_RADIX = 32768  # Blender's pass_index is 0..32767
SAMPLED_OCCLUSION_REL_TOL = 1e-2  # flow validity from sampled depth: 1 % (float32 passes, nearest pixel)


def read_layers(path) -> dict[str, np.ndarray]:
    """Passes of a multilayer EXR written by Blender: ``{"Depth": (H, W), "Normal": (H, W, 3), ...}``."""
    layers: dict[str, dict[str, np.ndarray]] = {}
    with OpenEXR.File(str(path), separate_channels=True) as f:
        for part in f.parts:
            for name, channel in part.channels.items():
                _view_layer, layer, component = name.rsplit(".", 2) if name.count(".") >= 2 else ("", *name.split("."))
                layers.setdefault(layer, {})[component] = np.array(channel.pixels, dtype=np.float32)
    order = {
        "Combined": "RGBA",
        "Noisy Image": "RGBA",
        "Depth": "Z",
        "Normal": "XYZ",
        "Vector": "XYZW",
        "Object Index": "X",
        "Material Index": "X",
        NORMAL_AOV: "RGB",
    }
    out = {}
    for layer, comps in layers.items():
        keys = order.get(layer, "".join(sorted(comps)))
        arr = np.stack([comps[k] for k in keys if k in comps], axis=-1)
        out[layer] = arr[..., 0] if arr.shape[-1] == 1 else arr
    return out


def depth(z: np.ndarray) -> np.ndarray:
    """(H, W) float32 depth in metres, +inf on background."""
    return np.where(z < BACKGROUND_DEPTH, z, np.inf).astype(np.float32)


def instance_ids(object_index: np.ndarray, material_index: np.ndarray | None = None) -> np.ndarray:
    """(H, W) uint32 instance ids from the index passes (exact: float32 holds integers to 2^24)."""
    ids = np.rint(object_index).astype(np.uint32)
    if material_index is not None:
        ids += np.rint(material_index).astype(np.uint32) * np.uint32(INDEX_RADIX)
    return ids


def camera_normals(
    normal_world: np.ndarray, camera_to_world: np.ndarray, rays: np.ndarray, hit: np.ndarray
) -> np.ndarray:
    """(H, W, 3) float32 OpenCV camera-frame unit normals facing the camera; 0 on background.

    ``rays``: (H*W, 3) camera-frame ray directions (to decide which side faces the camera).
    """
    H, W = hit.shape
    n = normal_world.reshape(-1, 3).astype(np.float64) @ camera_to_world[:3, :3]  # R^T n
    length = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    flip = np.einsum("ij,ij->i", n, rays) > 0
    n[flip] *= -1.0
    n[~hit.ravel()] = 0.0
    return n.reshape(H, W, 3).astype(np.float32)


def flows(vector: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(flow_fw, flow_bw), each (H, W, 2) float32 in pixels, x right, y down."""
    fw = np.stack([-vector[..., 2], vector[..., 3]], axis=-1)
    bw = np.stack([vector[..., 0], -vector[..., 1]], axis=-1)
    return fw.astype(np.float32), bw.astype(np.float32)


def flow_valid(
    flow: np.ndarray | None,
    depth_f: np.ndarray,
    ids_f: np.ndarray,
    depth_g: np.ndarray,
    ids_g: np.ndarray,
    motions: dict[int, np.ndarray],
    cam_pose_f: np.ndarray,
    cam_pose_g: np.ndarray,
    model: str,
    K_f: np.ndarray,
    K_g: np.ndarray,
    max_angle: float,
    gone: dict[int, set[int]] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Where a pass-derived flow is defined (docs/FORMAT.md ``flow_fw_valid``), from the passes of f and g.

    The surface point at each pixel is rebuilt from frame f's depth, carried with its object
    (``motions[id]``: world transform from frame f to g, from the scene model) and must be in front
    of camera g, land inside the image, and not lie behind what frame g's depth pass sees at the
    landing pixel (unless that pixel shows the same object).

    ``flow`` is the Vector-pass flow; None reprojects the rebuilt point instead (used for
    orthographic cameras, whose Vector pass Cycles gets wrong). Returns (flow, valid), (H, W, 2)
    float32 and (H, W) bool.

    ``gone`` maps the id of each object that is invisible at g to the ids of its children visible
    at g (fragments of a broken object). Cycles gives such points no motion (zero vectors), so
    their flow is reprojected: a point whose landing pixel shows one of the children is carried
    again with that child's motion (the child holds it: fragments tile their parent) and must land
    on that child at the expected depth; any other point must land on a surface at its own depth.
    """
    H, W = depth_f.shape
    hit = np.isfinite(depth_f.ravel()) & (ids_f.ravel() > 0)
    idx = np.flatnonzero(hit)
    valid = np.zeros(H * W, dtype=bool)
    out_flow = np.zeros((H * W, 2)) if flow is None else flow.reshape(-1, 2).astype(np.float64)
    if len(idx) == 0:
        return out_flow.reshape(H, W, 2).astype(np.float32), valid.reshape(H, W)
    uv0 = pixel_centres(W, H)[idx]
    p_cam = points_at_depth(model, K_f, uv0, depth_f.ravel()[idx], max_angle)
    X = p_cam @ cam_pose_f[:3, :3].T + cam_pose_f[:3, 3]
    ids = ids_f.ravel()[idx]
    to_cam = invert(cam_pose_g)

    def carry(movers):
        Xg = np.empty_like(X)
        for k in np.unique(movers):
            sel = movers == k
            M = motions.get(int(k), np.eye(4))
            Xg[sel] = X[sel] @ M[:3, :3].T + M[:3, 3]
        cam_g = Xg @ to_cam[:3, :3].T + to_cam[:3, 3]
        return (cam_g, *project(model, K_g, cam_g, max_angle))

    def look(uv):
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        j = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, W - 1)
        i = np.clip(np.floor(uv[:, 1]).astype(np.int64), 0, H - 1)
        return inside, depth_g[i, j].astype(np.float64), ids_g[i, j]

    cam_g, uv_g, in_front = carry(ids)
    lost = np.isin(ids, list(gone)) if gone else np.zeros(len(ids), dtype=bool)
    if flow is None:
        out_flow[idx] = uv_g - uv0
    else:
        out_flow[idx[lost]] = uv_g[lost] - uv0[lost]
    uv = uv0 + out_flow[idx]
    inside, seen_depth, seen_id = look(uv)
    ok = in_front & inside
    expected = depth_of(model, cam_g)
    unoccluded = (seen_id == ids) | (seen_depth >= expected * (1.0 - SAMPLED_OCCLUSION_REL_TOL))
    if lost.any():  # points whose object is gone at g (see docstring)
        movers = ids.copy()
        for k, children in gone.items():
            sel = lost & (ids == k) & np.isin(seen_id, list(children))
            movers[sel] = seen_id[sel]
        moved = lost & (movers != ids)
        cam_2, uv_2, front_2 = carry(movers)
        inside_2, depth_2, id_2 = look(uv_2)
        out_flow[idx[moved]] = uv_2[moved] - uv0[moved]
        cam_g[moved], ok[moved] = cam_2[moved], (front_2 & inside_2 & (id_2 == movers))[moved]
        seen_depth[moved] = depth_2[moved]
        expected = depth_of(model, cam_g)
        at_place = np.abs(seen_depth - expected) <= expected * SAMPLED_OCCLUSION_REL_TOL
        unoccluded[lost] = at_place[lost]
    valid[idx[ok & unoccluded]] = True
    return out_flow.reshape(H, W, 2).astype(np.float32), valid.reshape(H, W)
