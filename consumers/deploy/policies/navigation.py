"""Navigation towards a goal direction while avoiding obstacles, from depth or from uncertainty.

From metric depth (TinyDepth, thesis eq. 5.9-5.10): only the top half of the image is used (the
bottom half sees the floor); pixels farther than ``z_safe`` are *safe*, the geometric centre of the
largest safe blob is the local direction ``v_l``, and with ``Z_min`` the closest depth of that half

    gamma = 1 / (1 + exp(-1 / Z_min)),    v_d = gamma * v_l + (1 - gamma) * v_g.

From optical-flow uncertainty (Ajna, eq. 2.22-2.25): higher uncertainty means closer, so
``Z = 1 / uncertainty`` stands in for depth (only its ratios matter). In a neighbourhood N of
``radius`` pixels around the goal point ``v_g``: ``Z_close = min Z``; N is split into ``sectors``
angular sectors around ``v_g`` with ``Z_o,i`` the closest value of each, and the second most unsafe
region is ``Z_o = min {Z_o,i > Z_close + delta}``; ``v_free`` is the centre of the largest free blob
in N (uncertainty below ``free_threshold``, Otsu's threshold over N by default), and

    w = 1 / (1 + exp(-Z_o / Z_close)),    v~_g = (1 - w) * v_g + w * v_free.

Both return a ``Direction`` in pixels; ``NavigationController`` turns it into sticks through a PID on
the image-plane error to the image centre (the current heading, eq. 2.23 / 5.11).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from skimage.filters import threshold_otsu

from .pid import PID
from .regions import centroid, image_error, largest_blob


@dataclass(frozen=True)
class Direction:
    point: np.ndarray  # v_d / v~_g: where to head, (x, y) px
    local: np.ndarray  # v_l / v_free
    weight: float  # gamma / w: the share of the local direction
    closest: float  # Z_min / Z_close


def depth_gamma(z_min: float) -> float:
    """Eq. 5.10; 1/2 far away, 1 at contact."""
    if not z_min > 0:
        return 1.0
    return 1.0 / (1.0 + math.exp(-1.0 / z_min))


def safe_mask(depth: np.ndarray, z_safe: float) -> np.ndarray:
    """Safe pixels of the top half: finite depth farther than ``z_safe`` (the rest is all False)."""
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth: expected an HxW map, got shape {d.shape}")
    m = np.zeros(d.shape, dtype=bool)
    top = d[: d.shape[0] // 2]
    m[: d.shape[0] // 2] = np.isfinite(top) & (top > z_safe)
    return m


def navigate_depth(depth: np.ndarray, goal, z_safe: float = 1.0) -> Direction:
    """Eq. 5.9-5.10. With no safe pixel, ``v_l`` is the farthest point of the top half."""
    d = np.asarray(depth, dtype=np.float64)
    safe = safe_mask(d, z_safe)
    top = d[: d.shape[0] // 2]
    valid = np.isfinite(top) & (top > 0)
    if not valid.any():
        raise ValueError("depth: no valid pixel in the top half")
    z_min = float(top[valid].min())
    v_l = centroid(largest_blob(safe))
    if v_l is None:
        far = np.where(valid, top, -np.inf)
        y, x = np.unravel_index(int(np.argmax(far)), far.shape)
        v_l = np.array([x + 0.5, y + 0.5])
    gamma = depth_gamma(z_min)
    v_g = np.asarray(goal, dtype=np.float64)
    return Direction(point=gamma * v_l + (1 - gamma) * v_g, local=v_l, weight=gamma, closest=z_min)


def _uncertainty_magnitude(u: np.ndarray) -> np.ndarray:
    u = np.asarray(u, dtype=np.float64)
    if u.ndim == 3:  # two channels (x, y), either layout
        u = np.linalg.norm(u, axis=0 if u.shape[0] == 2 else 2)
    if u.ndim != 2:
        raise ValueError(f"uncertainty: expected HxW, 2xHxW or HxWx2, got shape {u.shape}")
    return u


def navigate_uncertainty(
    uncertainty: np.ndarray,
    goal,
    radius: float,
    delta: float = 0.1,
    sectors: int = 8,
    free_threshold: float | None = None,
    eps: float = 1e-6,
) -> Direction:
    """Eq. 2.22-2.25 on an uncertainty map (HxW, or its two flow channels)."""
    u = _uncertainty_magnitude(uncertainty)
    h, w = u.shape
    gx, gy = (float(v) for v in goal)
    ys, xs = np.mgrid[0:h, 0:w]
    dx, dy = xs + 0.5 - gx, ys + 0.5 - gy
    hood = (dx * dx + dy * dy <= radius * radius) & np.isfinite(u)
    if not hood.any():
        raise ValueError(f"navigation: the neighbourhood of radius {radius} px around {goal} is empty")
    z = 1.0 / np.maximum(u, eps)
    z_close = float(z[hood].min())
    sector = ((np.arctan2(dy, dx) + math.pi) / (2 * math.pi) * sectors).astype(int) % sectors
    z_oi = np.array([z[hood & (sector == i)].min() for i in range(sectors) if (hood & (sector == i)).any()])
    farther = z_oi[z_oi > z_close + delta]
    z_o = float(farther.min()) if farther.size else z_close + delta
    weight = 1.0 / (1.0 + math.exp(-z_o / z_close))
    thr = (
        free_threshold
        if free_threshold is not None
        else (float(threshold_otsu(u[hood])) if np.ptp(u[hood]) > 0 else float(u[hood].max()))
    )
    v_free = centroid(largest_blob(hood & (u <= thr)))
    if v_free is None:
        y, x = np.unravel_index(int(np.argmin(np.where(hood, u, np.inf))), u.shape)
        v_free = np.array([x + 0.5, y + 0.5])
    v_g = np.array([gx, gy])
    return Direction(point=(1 - weight) * v_g + weight * v_free, local=v_free, weight=weight, closest=z_close)


class NavigationController:
    """Heads for a ``Direction`` (eq. 2.23-2.24 / 5.11): the error from the image centre to the
    direction's point, through one PID per image axis, to sticks.

    ``lateral`` picks what the horizontal error drives: ``"yaw"`` (the thesis's copter and the
    Tiny Car, which can only turn) or ``"roll"`` (the Bee drone's sideways motion); the vertical
    error drives the throttle (copter only), and ``forward`` is the constant forward stick (pitch
    for a copter, throttle for a car).
    """

    def __init__(
        self, pid_x: PID, pid_y: PID | None = None, vehicle: str = "copter", lateral: str = "yaw", forward: float = 0.5
    ):
        if vehicle not in ("copter", "car"):
            raise ValueError(f"navigation.vehicle: 'copter' or 'car', got {vehicle!r}")
        if lateral not in ("yaw", "roll"):
            raise ValueError(f"navigation.lateral: 'yaw' or 'roll', got {lateral!r}")
        if vehicle == "car" and lateral == "roll":
            raise ValueError("navigation.lateral: a car can only yaw")
        self.pid_x, self.pid_y = pid_x, pid_y
        self.vehicle, self.lateral, self.forward = vehicle, lateral, float(np.clip(forward, -1, 1))

    def reset(self) -> None:
        self.pid_x.reset()
        if self.pid_y is not None:
            self.pid_y.reset()

    def update(self, direction: Direction | np.ndarray, image_shape, dt: float) -> np.ndarray:
        """Sticks (roll, pitch, throttle, yaw) towards the direction's point."""
        point = direction.point if isinstance(direction, Direction) else direction
        ex, ey = image_error(point, image_shape)
        ux = float(np.clip(self.pid_x.update(ex, dt), -1, 1))
        sticks = np.zeros(4)
        if self.vehicle == "car":
            sticks[3], sticks[2] = ux, self.forward
            return sticks
        sticks[0 if self.lateral == "roll" else 3] = ux
        sticks[1] = self.forward
        if self.pid_y is not None:
            sticks[2] = float(np.clip(-self.pid_y.update(ey, dt), -1, 1))  # image y down, throttle up
        return sticks
