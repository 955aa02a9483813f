"""What both renderers (exact ray casting and Cycles) share: the modality set, rigid motion, boundaries.

Each renderer turns a Scene into the same per-frame arrays (docs/FORMAT.md); the code that must
give the same answer on both paths lives here once, so neither imports the other.
"""

from __future__ import annotations

import numpy as np

MODALITIES = ("rgb", "depth", "normals", "instance", "semantic", "flow_fw", "flow_bw", "boundary")


def gather(vectors: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Columns ``idx`` of component-first vectors (3, N) as a new (3, M) array, one row at a time
    (numpy gathers contiguous 1-D rows several times faster than rows of an (N, 3) array)."""
    out = np.empty((len(vectors), len(idx)), dtype=vectors.dtype)
    for row, source in zip(out, vectors):
        np.take(source, idx, out=row)
    return out


def motion_transforms(object_poses_f: np.ndarray, object_poses_g: np.ndarray) -> np.ndarray:
    """(N, 4, 4) world-to-world transforms carrying each object's points from frame f to frame g.

    ``pose_g @ inv(pose_f)``; the general inverse is used so scaled object poses work too. An object
    whose pose is the same at f and g gets the identity exactly (not ``pose @ inv(pose)``, which is
    the identity only to rounding), so its points keep their place bit for bit.
    """
    motions = object_poses_g @ np.linalg.inv(object_poses_f)
    motions[still_objects(object_poses_f, object_poses_g)] = np.eye(4)
    return motions


def still_objects(object_poses_f: np.ndarray, object_poses_g: np.ndarray) -> np.ndarray:
    """(N,) bool: objects whose pose is identical at frames f and g."""
    n = len(object_poses_f)
    return np.all(object_poses_f.reshape(n, 16) == object_poses_g.reshape(n, 16), axis=1)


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
