"""Scene model -> Blender datablocks: meshes with UVs, objects with per-frame keyframes, the camera.

Blender frame ``f`` is scene frame ``f`` (frame_start = 0). Blender's camera looks down its local
−z with y up; an OpenCV camera-to-world pose ``P`` becomes ``P @ CV_TO_BLENDER``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from worldgen.scene import Camera, Scene, SceneObject

from .passes import INDEX_RADIX

CV_TO_BLENDER = np.diag([1.0, -1.0, -1.0, 1.0])
SENSOR_WIDTH = 36.0  # mm; any value works, intrinsics are set through the lens/sensor ratio
PANORAMA = {
    "fisheye_equidistant": "FISHEYE_LENS_POLYNOMIAL",
    "fisheye_equisolid": "FISHEYE_EQUISOLID",
    "equirectangular": "EQUIRECTANGULAR",
}


def corner_uvs(obj: SceneObject) -> np.ndarray:
    """(3·faces, 2) UV per face corner: the mesh's own UVs, else a spherical projection about its centre."""
    mesh = obj.mesh
    uv = getattr(mesh.visual, "uv", None)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if uv is not None and len(uv) == len(mesh.vertices):
        return np.asarray(uv, dtype=np.float32)[faces].reshape(-1, 2)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    p = v - (v.max(axis=0) + v.min(axis=0)) / 2
    r = np.linalg.norm(p, axis=1)
    u = np.arctan2(p[:, 1], p[:, 0]) / (2 * math.pi) + 0.5
    w = np.arccos(np.clip(np.divide(p[:, 2], r, out=np.zeros_like(r), where=r > 0), -1, 1)) / math.pi
    corner = np.stack([u, 1.0 - w], axis=1)[faces]  # (F, 3, 2)
    # faces straddling the seam: unwrap u within the face so the texture does not smear across it
    span = corner[:, :, 0].max(axis=1) - corner[:, :, 0].min(axis=1)
    seam = span > 0.5
    corner[seam, :, 0] = np.where(corner[seam, :, 0] < 0.5, corner[seam, :, 0] + 1.0, corner[seam, :, 0])
    return corner.reshape(-1, 2).astype(np.float32)


def make_mesh(bpy, obj: SceneObject):
    """A Blender mesh with the object's triangles, UVs and (smooth objects) its exact vertex normals."""
    mesh = obj.mesh
    v = np.asarray(mesh.vertices, dtype=np.float32)
    f = np.asarray(mesh.faces, dtype=np.int32)
    me = bpy.data.meshes.new(obj.name)
    me.vertices.add(len(v))
    me.vertices.foreach_set("co", v.ravel())
    me.loops.add(f.size)
    me.loops.foreach_set("vertex_index", f.ravel())
    me.polygons.add(len(f))
    me.polygons.foreach_set("loop_start", np.arange(0, f.size, 3, dtype=np.int32))
    me.update(calc_edges=True)
    me.uv_layers.new(name="UVMap").data.foreach_set("uv", corner_uvs(obj).ravel())
    if obj.smooth:  # the ray-cast path interpolates trimesh's vertex normals: give Cycles the same ones
        me.shade_smooth()
        me.normals_split_custom_set_from_vertices(np.asarray(mesh.vertex_normals, dtype=np.float32))
    else:
        me.shade_flat()
    return me


def keyframe_poses(bobj, poses: np.ndarray, post: np.ndarray | None = None) -> None:
    """Set ``matrix_world`` per frame as location/quaternion/scale keys (one key per frame, linear)."""
    bobj.rotation_mode = "QUATERNION"
    static = bool(np.all(poses == poses[0]))
    prev = None
    for f, P in enumerate(poses):
        M = P if post is None else P @ post
        lin = M[:3, :3]
        scale = np.linalg.norm(lin, axis=0)
        q = Rotation.from_matrix(lin / scale).as_quat()  # x, y, z, w
        q = np.array([q[3], q[0], q[1], q[2]])
        if prev is not None and q @ prev < 0:  # keep quaternions on one hemisphere: no spins between keys
            q = -q
        prev = q
        bobj.location = M[:3, 3]
        bobj.rotation_quaternion = q
        bobj.scale = scale
        if static:
            return
        for path in ("location", "rotation_quaternion", "scale"):
            bobj.keyframe_insert(path, frame=f)
    linear_interpolation(bobj)


def linear_interpolation(bid) -> None:
    """Linear interpolation between keys (motion blur sees straight segments between frames)."""
    anim = bid.animation_data
    if anim is None or anim.action is None:
        return
    for layer in getattr(anim.action, "layers", []):
        for strip in layer.strips:
            for bag in strip.channelbags:
                for fc in bag.fcurves:
                    for k in fc.keyframe_points:
                        k.interpolation = "LINEAR"
    for fc in getattr(anim.action, "fcurves", []) or []:
        for k in fc.keyframe_points:
            k.interpolation = "LINEAR"


def constant_interpolation(bid) -> None:
    """Hold each key until the next (things that jump between frames and must not smear)."""
    for fc in _fcurves(bid):
        for k in fc.keyframe_points:
            k.interpolation = "CONSTANT"


def add_object(bpy, collection, obj: SceneObject, material):
    me = make_mesh(bpy, obj)
    me.materials.append(material)
    bobj = bpy.data.objects.new(obj.name, me)
    collection.objects.link(bobj)
    if obj.instance_id >= INDEX_RADIX * INDEX_RADIX:
        raise ValueError(
            f"object {obj.name!r}: instance id {obj.instance_id} exceeds the Cycles index passes (< {INDEX_RADIX**2})"
        )
    bobj.pass_index = obj.instance_id % INDEX_RADIX
    material.pass_index = obj.instance_id // INDEX_RADIX
    keyframe_poses(bobj, obj.poses)
    keyframe_visibility(bobj, obj.visible)
    return bobj


def keyframe_visibility(bobj, visible) -> None:
    """``hide_render`` keyed per frame with constant interpolation (an object absent from a frame is
    not drawn, shadows nothing and has no pass values there); None: always shown, no keys."""
    if visible is None:
        return
    for f, shown in enumerate(visible):
        bobj.hide_render = not bool(shown)
        bobj.keyframe_insert("hide_render", frame=f)
    for fc in _fcurves(bobj):
        if fc.data_path == "hide_render":
            for k in fc.keyframe_points:
                k.interpolation = "CONSTANT"


def _fcurves(bid) -> list:
    """Every F-curve of ``bid``'s action (Blender 5 layered actions and the legacy list)."""
    anim = bid.animation_data
    if anim is None or anim.action is None:
        return []
    out = [
        fc
        for layer in getattr(anim.action, "layers", [])
        for strip in layer.strips
        for bag in strip.channelbags
        for fc in bag.fcurves
    ]
    return out + list(getattr(anim.action, "fcurves", []) or [])


def lens_settings(cam: Camera, K: np.ndarray) -> dict[str, float]:
    """Blender camera data values for intrinsics K (horizontal sensor fit: shifts are in widths)."""
    W, H = cam.width, cam.height
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not math.isclose(fx, fy, rel_tol=1e-9) or K[0, 1] != 0.0:
        raise ValueError(
            f"camera {cam.name!r}: the Cycles renderer needs square pixels and no skew (fx = fy, got {fx}, {fy})"
        )
    out = {"shift_x": (W / 2 - cx) / W, "shift_y": (cy - H / 2) / W}
    if cam.model == "pinhole":
        out["lens"] = fx * SENSOR_WIDTH / W
    elif cam.model == "orthographic":
        out["ortho_scale"] = W / fx
    return out


def add_camera(bpy, collection, cam: Camera, scene_frames: int):
    """The camera object, keyframed per frame (pose, and lens when K changes per frame)."""
    data = bpy.data.cameras.new(cam.name)
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = SENSOR_WIDTH
    data.sensor_height = SENSOR_WIDTH * cam.height / cam.width
    data.clip_start, data.clip_end = 1e-3, 1e5
    if cam.model == "orthographic":
        data.type = "ORTHO"
    elif cam.model in PANORAMA:
        data.type = "PANO"
        data.panorama_type = PANORAMA[cam.model]
        set_panorama(data, cam)
    if cam.model in ("pinhole", "orthographic"):
        for f in range(scene_frames):
            for key, value in lens_settings(cam, cam.intrinsics(f)).items():
                setattr(data, key, value)
                if cam.K_frames is not None:
                    data.keyframe_insert(key, frame=f)
        linear_interpolation(data)
    if cam.fstop is not None:
        data.dof.use_dof = True
        data.dof.aperture_fstop = cam.fstop
        data.dof.focus_distance = cam.focus_distance
    bobj = bpy.data.objects.new(cam.name, data)
    collection.objects.link(bobj)
    keyframe_poses(bobj, cam.poses, post=CV_TO_BLENDER)
    return bobj


def set_panorama(data, cam: Camera) -> None:
    """Blender's panoramic parameters for our K (see worldgen.camera_models)."""
    K = cam.K
    W, H = cam.width, cam.height
    if cam.K_frames is not None:
        raise ValueError(f"camera {cam.name!r}: per-frame intrinsics are for pinhole cameras")
    if cam.model == "equirectangular":
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        # longitude a = (u - cx)/fx spans [-cx/fx, (W - cx)/fx]; Blender's longitude grows to the left
        data.longitude_min = -(W - cx) / fx
        data.longitude_max = cx / fx
        data.latitude_min = -(H - cy) / fy
        data.latitude_max = cy / fy
        return
    fx = K[0, 0]
    if not (math.isclose(K[0, 2], W / 2) and math.isclose(K[1, 2], H / 2) and math.isclose(K[1, 1], fx)):
        raise ValueError(f"camera {cam.name!r}: Cycles fisheyes need a centred principal point and fx = fy")
    half = min(cam.max_angle, math.pi)
    data.fisheye_fov = 2 * half
    lens = fx * SENSOR_WIDTH / W  # focal length in sensor millimetres (the sensor spans W pixels)
    if cam.model == "fisheye_equisolid":
        data.fisheye_lens = lens
    else:
        # theta = r / lens. Blender's own FISHEYE_EQUIDISTANT spreads the field of view over the
        # image width *and* height (elliptic for W != H), so the lens polynomial is used instead.
        data.fisheye_polynomial_k0 = 0.0
        data.fisheye_polynomial_k1 = -1.0 / lens  # Blender's polynomial gives -theta (its default k1 < 0)
        data.fisheye_polynomial_k2 = data.fisheye_polynomial_k3 = data.fisheye_polynomial_k4 = 0.0


def build_scene(bpy, scene: Scene, camera: int, materials) -> dict:
    """Populate the (empty) current Blender scene; returns the Blender objects by role."""
    bscene = bpy.context.scene
    col = bscene.collection
    objects = [add_object(bpy, col, o, materials(o)) for o in scene.objects]
    cam = add_camera(bpy, col, scene.cameras[camera], scene.frames)
    bscene.camera = cam
    bscene.render.resolution_x, bscene.render.resolution_y = scene.cameras[camera].width, scene.cameras[camera].height
    bscene.render.pixel_aspect_x = bscene.render.pixel_aspect_y = 1.0
    bscene.frame_start, bscene.frame_end = 0, scene.frames - 1
    bscene.frame_set(0)
    bscene.render.fps = max(1, round(scene.fps))
    bscene.render.fps_base = bscene.render.fps / scene.fps
    return {"objects": objects, "camera": cam}
