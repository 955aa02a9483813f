"""Geometric lens effects after rendering: Brown-Conrady distortion (OpenCV's model), chromatic aberration,
vignetting, with the ground truth remapped by the same mapping as the rgb.

The renderer draws an ideal pinhole image. For every pixel centre p_d of the distorted image, OpenCV's
``undistortPointsIter`` finds the pinhole point p_u with D(p_u) = p_d, and ``cv2.remap`` samples the
pinhole image there. The pinhole render is padded (a larger image with the same focal length) so every
p_u of a barrel lens lies inside it: the distorted image has no empty border and all ground truth stays
defined. Sampling per modality:

- ``rgb``: bilinear; with chromatic aberration the red (blue) channel samples U(c + (p_d - c)/s) with
  s = 1 + ca (1 - ca) about the principal point c;
- ``depth``, ``normals``, ``disparity``: bilinear where the 2x2 footprint lies on one smooth surface
  (all finite, relative depth spread <= the boundary threshold), else nearest, so no value is invented
  across an occlusion edge (normals are renormalised);
- ids, masks, ``tof_image``: nearest;
- flow: not a remapped vector field. The pixel p_d sees the pinhole point p_u, which moves to
  p_u + f_u(p_u) in the other frame's pinhole image and hence to D(p_u + f_u) in its distorted image:
  ``flow_d(p_d) = D(p_u + f_u(p_u)) - p_d``, with f_u sampled like depth and D OpenCV's forward model
  (``projectPoints``). It is valid where the pinhole flow was and D(p_u + f_u) lies inside the image.

cv2.remap quantises bilinear weights to 1/32 pixel; results are exact to that.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..spec.sensors import LensSpec

_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
MAX_PAD_FRACTION = 1.0  # pad at most one image size per side (a stronger barrel leaves a black border)


def pixel_grid(width: int, height: int) -> np.ndarray:
    """(H, W, 2) pixel centres (j + 0.5, i + 0.5)."""
    jj, ii = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return np.stack([jj, ii], axis=-1)


def undistort(points: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """Pinhole pixel coordinates p_u with D(p_u) = points, for any (..., 2) array (same image coordinates)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    dist = np.asarray(dist, np.float64)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x: the iterating variant has its own name
        out = cv2.undistortPointsIter(pts, K, dist, None, K, _CRITERIA)
    else:
        out = cv2.undistortPoints(pts, K, dist, R=None, P=K, criteria=_CRITERIA)
    return out.reshape(np.shape(points))


def distort(points: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """D(p): distorted pixel coordinates of pinhole pixel coordinates (..., 2), OpenCV's forward model."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    normalised = np.column_stack([(pts[:, 0] - K[0, 2]) / K[0, 0], (pts[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(pts))])
    out, _ = cv2.projectPoints(normalised, np.zeros(3), np.zeros(3), K, np.asarray(dist, np.float64))
    return out.reshape(np.shape(points))


class LensMapping:
    """The per-camera mapping from the padded pinhole render to the distorted image."""

    def __init__(self, lens: LensSpec, K: np.ndarray, width: int, height: int, depth_jump: float = 0.05):
        self.lens, self.K, self.W, self.H = lens, np.asarray(K, np.float64), width, height
        self.depth_jump = depth_jump
        self.dist = np.array(lens.distortion(), dtype=np.float64)
        grid = pixel_grid(width, height)
        self.centre = np.array([self.K[0, 2], self.K[1, 2]])
        self.sources = {}
        scales = {"g": 1.0}
        if lens.chromatic_aberration:
            scales.update(r=1.0 + lens.chromatic_aberration, b=1.0 - lens.chromatic_aberration)
        for ch, s in scales.items():
            p = self.centre + (grid - self.centre) / s
            self.sources[ch] = undistort(p, self.K, self.dist) if lens.geometric else p
        pu = self.sources["g"]
        every = np.concatenate([v.reshape(-1, 2) for v in self.sources.values()])
        every = every[np.all(np.isfinite(every), axis=1)]
        lo = np.floor(every.min(0)) if len(every) else np.zeros(2)
        hi = np.ceil(every.max(0)) if len(every) else np.array([width, height], float)
        cap = np.array([width, height]) * MAX_PAD_FRACTION
        self.identity = not lens.geometric and not lens.chromatic_aberration
        self.pad_lo = np.clip(-lo + 1, 0, cap).astype(int)  # (x, y) pixels added left/top
        self.pad_hi = np.clip(hi - [width, height] + 1, 0, cap).astype(int)
        if self.identity:
            self.pad_lo = self.pad_hi = np.zeros(2, int)
        self.pinhole = pu  # (H, W, 2) source point of each distorted pixel, unpadded pinhole coordinates
        normalised = (pu - self.centre) / [self.K[0, 0], self.K[1, 1]]
        self.cos_theta = 1.0 / np.sqrt(1.0 + (normalised**2).sum(-1))

    def render_size(self) -> tuple[int, int, np.ndarray]:
        """(W, H, K) of the padded pinhole camera to render."""
        W = self.W + int(self.pad_lo[0] + self.pad_hi[0])
        H = self.H + int(self.pad_lo[1] + self.pad_hi[1])
        K = self.K.copy()
        K[0, 2] += self.pad_lo[0]
        K[1, 2] += self.pad_lo[1]
        return W, H, K

    def _maps(self, ch: str = "g") -> tuple[np.ndarray, np.ndarray]:
        src = self.sources[ch] + self.pad_lo - 0.5  # cv2.remap: pixel (i, j) has its centre at (j, i)
        return src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)

    @staticmethod
    def _remap(arr: np.ndarray, mx, my, interp) -> np.ndarray:
        arr = np.asarray(arr)
        if arr.ndim == 3 and arr.shape[2] > 4:
            return np.concatenate(
                [LensMapping._remap(arr[..., i : i + 4], mx, my, interp) for i in range(0, arr.shape[2], 4)], axis=-1
            )
        out = cv2.remap(arr, mx, my, interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return out.reshape(mx.shape + arr.shape[2:])

    def nearest(self, arr: np.ndarray) -> np.ndarray:
        mx, my = self._maps()
        a = np.asarray(arr)
        if a.dtype == np.bool_:
            return self._remap(a.astype(np.uint8), mx, my, cv2.INTER_NEAREST).astype(bool)
        if a.dtype == np.uint32:  # cv2 has no uint32: ids fit exactly in float64 up to 2^53
            return self._remap(a.astype(np.float64), mx, my, cv2.INTER_NEAREST).astype(np.uint32)
        return self._remap(a, mx, my, cv2.INTER_NEAREST)

    def smooth_mask(self, depth: np.ndarray) -> np.ndarray:
        """(H, W) True where the bilinear footprint of p_u lies on one smooth surface of ``depth``."""
        src = self.pinhole + self.pad_lo - 0.5
        j0, i0 = np.floor(src[..., 0]).astype(np.int64), np.floor(src[..., 1]).astype(np.int64)
        h, w = depth.shape
        inside = (j0 >= 0) & (i0 >= 0) & (j0 + 1 < w) & (i0 + 1 < h)
        j0c, i0c = np.clip(j0, 0, w - 2), np.clip(i0, 0, h - 2)
        corners = np.stack([depth[i0c, j0c], depth[i0c, j0c + 1], depth[i0c + 1, j0c], depth[i0c + 1, j0c + 1]])
        finite = np.all(np.isfinite(corners), axis=0)
        with np.errstate(invalid="ignore"):
            spread = corners.max(0) - corners.min(0)
            smooth = finite & (spread <= self.depth_jump * corners.min(0))
        return inside & smooth

    def continuous(self, arr: np.ndarray, smooth: np.ndarray) -> np.ndarray:
        """Bilinear on smooth footprints, nearest elsewhere (inf/NaN never enter an interpolation)."""
        mx, my = self._maps()
        a = np.asarray(arr, dtype=np.float32)
        near = self._remap(a, mx, my, cv2.INTER_NEAREST)
        lin = self._remap(np.where(np.isfinite(a), a, 0).astype(np.float32), mx, my, cv2.INTER_LINEAR)
        mask = smooth if a.ndim == 2 else smooth[..., None]
        return np.where(mask, lin, near)

    def rgb(self, rgb: np.ndarray) -> np.ndarray:
        """Distortion, chromatic aberration and vignetting of a linear rgb image (H', W', 3)."""
        a = np.asarray(rgb, dtype=np.float32)
        out = np.empty((self.H, self.W, 3), dtype=np.float32)
        for k, ch in enumerate("rgb"):
            mx, my = self._maps(ch if ch in self.sources else "g")
            out[..., k] = self._remap(np.ascontiguousarray(a[..., k]), mx, my, cv2.INTER_LINEAR)
        return out * self.vignette()[..., None]

    def vignette(self) -> np.ndarray:
        """(H, W) gain 1 - v + v cos^4(theta), theta the angle of the pixel's ray from the optical axis."""
        v = self.lens.vignetting
        return ((1.0 - v) + v * self.cos_theta**4).astype(np.float32)

    def flow(self, flow: np.ndarray, valid: np.ndarray, smooth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distorted-image flow and validity from the padded pinhole flow (see the module docstring)."""
        f_u = self.continuous(flow, smooth).astype(np.float64)
        target = distort(self.pinhole + f_u, self.K, self.dist) if self.lens.geometric else self.pinhole + f_u
        grid = pixel_grid(self.W, self.H)
        ok = self.nearest(valid) & np.all(np.isfinite(target), axis=-1)
        ok &= (target[..., 0] >= 0) & (target[..., 0] < self.W) & (target[..., 1] >= 0) & (target[..., 1] < self.H)
        out = np.where(ok[..., None], target - grid, 0.0)
        return out.astype(np.float32), ok

    def apply(self, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Every image modality of one frame, from the padded pinhole render to the distorted image."""
        out = dict(arrays)
        if self.identity:
            if "rgb" in out:
                out["rgb"] = (np.asarray(out["rgb"], np.float32) * self.vignette()[..., None]).astype(np.float32)
            return out
        depth = arrays.get("depth")
        smooth = self.smooth_mask(depth) if depth is not None else np.zeros((self.H, self.W), bool)
        for name, arr in arrays.items():
            if name == "rgb":
                out[name] = self.rgb(arr)
            elif name in ("depth", "disparity"):
                out[name] = self.continuous(arr, smooth) if name == "disparity" else self._depth(arr, smooth)
            elif name == "normals":
                n = self.continuous(arr, smooth)
                length = np.linalg.norm(n, axis=-1, keepdims=True)
                out[name] = np.divide(n, length, out=np.zeros_like(n), where=length > 0).astype(np.float32)
            elif name in ("flow_fw", "flow_bw"):
                out[name], out[name + "_valid"] = self.flow(arr, arrays[name + "_valid"], smooth)
            elif name.endswith("_valid") and name[:-6] in arrays:
                continue  # written with its flow
            elif np.ndim(arr) >= 2 and np.shape(arr)[:2] == self.padded_shape():
                out[name] = self.nearest(arr)
        return out

    def _depth(self, depth: np.ndarray, smooth: np.ndarray) -> np.ndarray:
        mx, my = self._maps()
        near = self._remap(np.asarray(depth, np.float32), mx, my, cv2.INTER_NEAREST)
        outside = ~(
            (mx >= -0.5) & (my >= -0.5) & (mx < self.padded_shape()[1] - 0.5) & (my < self.padded_shape()[0] - 0.5)
        )
        near[outside] = np.inf  # beyond the padded render (only past MAX_PAD_FRACTION): nothing seen
        return np.where(smooth, self.continuous(depth, smooth), near).astype(np.float32)

    def padded_shape(self) -> tuple[int, int]:
        W, H, _ = self.render_size()
        return H, W
