"""Hole outlines for the gap task: simple polygons in the wall plane, metres, centred on the origin.

Every outline is a counter-clockwise simple polygon (shapely-valid), rotated in the wall plane and
scaled so the longer side of its axis-aligned box on the wall is ``size``. The clearance of a hole is the radius of
its largest inscribed circle
(:func:`inscribed_circle`, shapely's polylabel-based maximum inscribed circle to 1e-6 m).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from ..randomness import draw

# An irregular cartoon silhouette (a cat's head with two ears), unit scale; the thesis's fourth shape.
CARTOON = np.array(
    [
        (-0.50, -0.40),
        (-0.30, -0.52),
        (0.05, -0.55),
        (0.35, -0.48),
        (0.52, -0.25),
        (0.55, 0.05),
        (0.48, 0.30),
        (0.56, 0.62),
        (0.30, 0.45),
        (0.10, 0.50),
        (-0.12, 0.48),
        (-0.35, 0.63),
        (-0.45, 0.30),
        (-0.58, 0.05),
        (-0.60, -0.20),
    ]
)


GENERATED = ("star", "superellipse", "egg", "infinity", "rectangle", "cartoon")  # what shape = "random" draws from


class HoleError(ValueError):
    """A hole outline that is not a simple polygon, or a mask image without a region."""


def star(rng: np.random.Generator, vertices: int, roughness: float) -> np.ndarray:
    """A random star-shaped polygon: corners at sorted random angles, radii 1 +- roughness."""
    angles = np.sort(rng.uniform(0, 2 * math.pi, vertices))
    radii = 1.0 + roughness * rng.uniform(-1, 1, vertices)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)


def superellipse(exponent: float, aspect: float, n: int = 128) -> np.ndarray:
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    e = 2.0 / exponent
    return np.stack([np.sign(c) * np.abs(c) ** e, aspect * np.sign(s) * np.abs(s) ** e], axis=1)


def egg(aspect: float, n: int = 128) -> np.ndarray:
    """An egg: an ellipse whose half-width grows towards its blunt (lower) end."""
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    y = np.sin(t)
    return np.stack([aspect * np.cos(t) * (1.0 - 0.18 * y), y], axis=1)


def infinity(n: int = 160) -> np.ndarray:
    """A figure-eight: a Cassini oval just past the lemniscate (b = 1.06 a), two lobes and a narrow waist."""
    a, b = 1.0, 1.06
    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
    r = np.sqrt(a**2 * np.cos(2 * t) + np.sqrt(b**4 - a**4 * np.sin(2 * t) ** 2))
    return np.stack([r * np.cos(t), r * np.sin(t)], axis=1)


def rectangle(aspect: float) -> np.ndarray:
    return np.array([(-1.0, -aspect), (1.0, -aspect), (1.0, aspect), (-1.0, aspect)])


def from_mask(path: str) -> np.ndarray:
    """The outline of the largest bright region (> 50 % grey) of an image, image y flipped to point up."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise HoleError(f"{path}: not a readable image")
    contours, _ = cv2.findContours((img > 127).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    contours = [c for c in contours if len(c) >= 3]
    if not contours:
        raise HoleError(f"{path}: no bright region to cut as a hole")
    c = max(contours, key=cv2.contourArea)[:, 0, :].astype(np.float64)
    return np.stack([c[:, 0], -c[:, 1]], axis=1)


def outline(hole, rng: np.random.Generator) -> np.ndarray:
    """(N, 2) outline of one [[generator.gap.holes]] entry, drawn from ``rng``: scaled, rotated, CCW, valid."""
    shape = hole.shape
    if shape == "random":
        shape = GENERATED[int(rng.integers(len(GENERATED)))]
    if shape == "star":
        pts = star(rng, int(draw(hole.vertices, rng)), float(draw(hole.roughness, rng)))
    elif shape == "superellipse":
        pts = superellipse(float(draw(hole.exponent, rng)), float(draw(hole.aspect, rng)))
    elif shape == "egg":
        pts = egg(float(draw(hole.aspect, rng)))
    elif shape == "infinity":
        pts = infinity()
    elif shape == "rectangle":
        pts = rectangle(float(draw(hole.aspect, rng)))
    elif shape == "cartoon":
        pts = CARTOON.copy()
    elif shape == "polygon":
        pts = np.asarray(hole.points, dtype=np.float64)
    else:
        pts = from_mask(hole.mask)
    size = float(draw(hole.size, rng))
    a = math.radians(float(draw(hole.rotation, rng)))
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    pts = pts @ R.T  # rotated first: size is the longest side of the box the hole occupies on the wall
    pts = pts - (pts.max(axis=0) + pts.min(axis=0)) / 2
    pts *= size / float(np.max(np.ptp(pts, axis=0)))
    poly = Polygon(pts)
    if not poly.is_valid or poly.area <= 0:
        raise HoleError(f"{shape} hole: outline is not a simple polygon ({shapely.is_valid_reason(poly)})")
    return np.asarray(orient(poly, 1.0).exterior.coords)[:-1]


def inscribed_circle(pts: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (2,) and radius of the largest circle inside the polygon (to 1e-6 m)."""
    line = shapely.maximum_inscribed_circle(Polygon(pts), 1e-6)
    (cx, cy), (bx, by) = np.asarray(line.coords)
    return np.array([cx, cy]), float(math.hypot(bx - cx, by - cy))


def check_mask_file(path: str) -> None:
    if not Path(path).is_file():
        raise HoleError(f"no such file: {path}")
    from_mask(path)
