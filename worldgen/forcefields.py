"""Force fields beyond gravity, evaluated per simulation step at each body's centre of mass.

Every field has a region (everywhere, a sphere or a box: the field acts on bodies whose centre
of mass is inside) and a strength that may be keyframed over time (piecewise
linear between ``(t, value)`` keys in seconds since frame 0, held constant before the first and
after the last; before recording starts, i.e. during warmup and settling, a field holds its
first key). A field returns forces in newtons for arrays of bodies, so the simulator applies
them with one ``applyExternalForce`` per body and step (held over Bullet's substeps of that step).

- :class:`Wind`: air moving at ``direction x strength`` m/s plus smooth turbulence; quadratic
  drag on the relative velocity, ``F = 1/2 rho Cd A |u - v| (u - v)``, with ``A`` the body's mean
  projected area (surface area / 4, exact for convex bodies by Cauchy's formula): light bodies
  are blown further than heavy ones of the same shape.
- :class:`Drag`: linear viscous drag ``F = -strength v`` (N s/m).
- :class:`Vortex`: tangential acceleration ``strength`` m/s^2 about an axis (plus an optional
  pull towards it), ``F = m a``.
- :class:`Attractor`: acceleration ``strength`` m/s^2 towards a point (negative repels),
  constant or falling off with the inverse square of the distance (``strength`` at 1 m).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

AIR_DENSITY = 1.225  # kg/m^3 at sea level, 15 C


@dataclass(frozen=True)
class Keyed:
    """A value over time: constant, or piecewise linear through ``(t, value)`` keys."""

    times: tuple[float, ...] = (0.0,)
    values: tuple[float, ...] = (1.0,)

    @staticmethod
    def constant(v: float) -> Keyed:
        return Keyed((0.0,), (float(v),))

    def __call__(self, t: float) -> float:
        return float(np.interp(t, self.times, self.values))


@dataclass(frozen=True)
class Region:
    kind: str = "everywhere"  # "everywhere" | "sphere" | "box"
    centre: tuple = (0.0, 0.0, 0.0)
    radius: float = 1.0
    low: tuple = (-1.0, -1.0, -1.0)
    high: tuple = (1.0, 1.0, 1.0)

    def contains(self, pos: np.ndarray) -> np.ndarray:
        if self.kind == "everywhere":
            return np.ones(len(pos), dtype=bool)
        if self.kind == "sphere":
            return np.linalg.norm(pos - np.asarray(self.centre), axis=1) <= self.radius
        if self.kind == "box":
            return np.all((pos >= np.asarray(self.low)) & (pos <= np.asarray(self.high)), axis=1)
        raise ValueError(f"unknown region kind {self.kind!r}")


@dataclass(frozen=True)
class BodyState:
    """What a field may depend on, one row per body."""

    position: np.ndarray  # (n, 3) centre of mass, world
    velocity: np.ndarray  # (n, 3)
    mass: np.ndarray  # (n,)
    area: np.ndarray  # (n,) mean projected area, m^2


@dataclass(frozen=True)
class Wind:
    direction: tuple = (1.0, 0.0, 0.0)
    strength: Keyed = Keyed.constant(5.0)  # wind speed, m/s
    turbulence: float = 0.0  # gust amplitude as a fraction of the speed
    turbulence_scale: float = 1.0  # metres: size of the gusts
    turbulence_period: float = 1.0  # seconds
    drag_coefficient: float = 1.0
    seed: int = 0
    region: Region = Region()
    _modes: tuple = field(default=(), init=False, repr=False, compare=False)

    def __post_init__(self):
        # a fixed random set of Fourier modes: smooth, divergence-agnostic gusts, deterministic in `seed`
        rng = np.random.default_rng(self.seed)
        k = rng.normal(size=(8, 3)) / self.turbulence_scale
        amp = rng.normal(size=(8, 3)) / np.sqrt(8)
        omega = rng.uniform(0.5, 1.5, size=8) * 2 * np.pi / self.turbulence_period
        phase = rng.uniform(0, 2 * np.pi, size=8)
        object.__setattr__(self, "_modes", (k, amp, omega, phase))

    def air_velocity(self, pos: np.ndarray, t: float) -> np.ndarray:
        d = np.asarray(self.direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        speed = self.strength(t)
        u = np.broadcast_to(d * speed, pos.shape).copy()
        if self.turbulence:
            k, amp, omega, phase = self._modes
            tt = t if np.isfinite(t) else 0.0  # before frame 0 the gusts are frozen (see physics.World)
            u += speed * self.turbulence * (np.sin(pos @ k.T + omega * tt + phase) @ amp)
        return u

    def force(self, s: BodyState, t: float) -> np.ndarray:
        rel = self.air_velocity(s.position, t) - s.velocity
        f = (
            0.5
            * AIR_DENSITY
            * self.drag_coefficient
            * s.area[:, None]
            * np.linalg.norm(rel, axis=1, keepdims=True)
            * rel
        )
        return np.where(self.region.contains(s.position)[:, None], f, 0.0)


@dataclass(frozen=True)
class Drag:
    strength: Keyed = Keyed.constant(0.1)  # N s/m
    region: Region = Region()

    def force(self, s: BodyState, t: float) -> np.ndarray:
        return np.where(self.region.contains(s.position)[:, None], -self.strength(t) * s.velocity, 0.0)


@dataclass(frozen=True)
class Vortex:
    centre: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (0.0, 0.0, 1.0)
    strength: Keyed = Keyed.constant(2.0)  # tangential acceleration, m/s^2 (right-handed about axis)
    inflow: float = 0.0  # acceleration towards the axis as a fraction of strength
    region: Region = Region()

    def force(self, s: BodyState, t: float) -> np.ndarray:
        a = np.asarray(self.axis, dtype=np.float64)
        a = a / np.linalg.norm(a)
        r = s.position - np.asarray(self.centre)
        r -= (r @ a)[:, None] * a  # radial part, perpendicular to the axis
        dist = np.linalg.norm(r, axis=1, keepdims=True)
        radial = np.divide(r, dist, out=np.zeros_like(r), where=dist > 1e-9)
        acc = self.strength(t) * (np.cross(a, radial) - self.inflow * radial)
        return np.where(self.region.contains(s.position)[:, None], s.mass[:, None] * acc, 0.0)


@dataclass(frozen=True)
class Attractor:
    point: tuple = (0.0, 0.0, 0.0)
    strength: Keyed = Keyed.constant(1.0)  # m/s^2 towards the point; negative repels
    falloff: str = "constant"  # "constant" | "inverse_square"
    min_distance: float = 0.05  # metres: inverse-square acceleration is capped at this distance
    region: Region = Region()

    def force(self, s: BodyState, t: float) -> np.ndarray:
        d = np.asarray(self.point) - s.position
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        unit = np.divide(d, dist, out=np.zeros_like(d), where=dist > 1e-9)
        scale = 1.0 if self.falloff == "constant" else 1.0 / np.maximum(dist, self.min_distance) ** 2
        acc = self.strength(t) * scale * unit
        return np.where(self.region.contains(s.position)[:, None], s.mass[:, None] * acc, 0.0)


FIELD_TYPES = (Wind, Drag, Vortex, Attractor)


def total_force(fields, s: BodyState, t: float) -> np.ndarray:
    out = np.zeros_like(s.position)
    for f in fields:
        out += f.force(s, t)
    return out
