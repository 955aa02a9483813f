"""Throws at a hovering camera: the aim in closed form, and the closest approach of the flight.

A throw starts at ``p0`` with speed ``s`` and must pass through the target ``c`` (the hover
position). With ``d = c − p0`` and constant acceleration ``g``, reaching ``c`` after time ``T`` needs
``v = (d − ½gT²)/T``; ``|v| = s`` is a quadratic in ``u = T²``:
``¼|g|²u² − (d·g + s²)u + |d|² = 0``. Its smaller positive root is the flat (direct) throw; no real root
means ``c`` is out of reach at that speed. A linear (flown) throw has ``g = 0`` and ``v = s·d/|d|``.
"""

from __future__ import annotations

import math

import numpy as np


class AimError(ValueError):
    """The target is out of reach for the launch speed."""


def aim(p0: np.ndarray, target: np.ndarray, speed: float, gravity: np.ndarray) -> tuple[np.ndarray, float]:
    """(launch velocity, flight time) that takes a body from ``p0`` through ``target`` at launch ``speed``."""
    d = np.asarray(target, np.float64) - np.asarray(p0, np.float64)
    g = np.asarray(gravity, np.float64)
    gg, dd = float(g @ g), float(d @ d)
    if gg == 0.0:
        T = math.sqrt(dd) / speed
        return d / T, T
    b = float(d @ g) + speed**2
    disc = b * b - gg * dd
    if disc < 0:
        raise AimError(f"target {math.sqrt(dd):.2f} m away is out of reach at {speed:.2f} m/s")
    u = (b - math.sqrt(disc)) / (0.5 * gg)  # the smaller T^2: the direct throw
    T = math.sqrt(u)
    return (d - 0.5 * g * u) / T, T


def min_elevation(distance: float, speed: float, g: float) -> float:
    """Smallest launch-point elevation (radians, seen from the target) from which ``speed`` reaches it.

    Reach from a point at horizontal range x and height y above the target needs s⁴ >= g(g x² − 2 y s²).
    """
    if g == 0:
        return -math.pi / 2
    lo, hi = -math.pi / 2 + 1e-6, math.pi / 2 - 1e-6

    def ok(e: float) -> bool:
        x, y = distance * math.cos(e), distance * math.sin(e)
        return speed**4 >= g * (g * x * x - 2 * y * speed**2)

    if ok(lo):
        return lo
    for _ in range(60):  # bisection: reachability grows with elevation
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def closest_approach(
    p0: np.ndarray, v: np.ndarray, g: np.ndarray, t0: float, point: np.ndarray, t_end: float
) -> tuple[float, np.ndarray, float]:
    """(time, position, distance) of the flight's closest approach to ``point`` over [t0, t_end].

    The squared distance is a quartic in s = t − t0; its minimum is at a real root of the cubic derivative
    or at an end of the interval.
    """
    p0, v, g, point = (np.asarray(a, np.float64) for a in (p0, v, g, point))
    r = p0 - point
    # |r + v s + ½ g s²|² differentiated: a3 s³ + a2 s² + a1 s + a0
    a3, a2 = 0.5 * float(g @ g), 1.5 * float(v @ g)
    a1, a0 = float(v @ v) + float(r @ g), float(r @ v)
    roots = np.roots([a3, a2, a1, a0]) if a3 != 0 else np.roots([a2, a1, a0]) if a2 != 0 else np.roots([a1, a0])
    span = max(t_end - t0, 0.0)
    cands = [0.0, span] + [float(z.real) for z in np.atleast_1d(roots) if abs(z.imag) < 1e-9 and 0 <= z.real <= span]
    pos = [p0 + v * s + 0.5 * g * s * s for s in cands]
    k = int(np.argmin([np.linalg.norm(p - point) for p in pos]))
    return t0 + cands[k], pos[k], float(np.linalg.norm(pos[k] - point))
