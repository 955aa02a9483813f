"""PID controller with anti-windup and a filtered derivative (thesis eq. 2.24 / 5.11).

``u = Kp e + Ki \u222b e dt + Kd de/dt`` on a scalar or a numpy vector of errors (one loop per
component). Anti-windup: the integral is clamped to ``integral_limit`` and, while the output is
saturated at ``output_limit``, stops integrating errors that push further into the limit
(conditional integration). The derivative is of the error through a first-order low-pass with time
constant ``derivative_tau`` (0: unfiltered); the first update has no derivative kick.
"""

from __future__ import annotations

import numpy as np


class PID:
    def __init__(
        self,
        kp: float,
        ki: float = 0.0,
        kd: float = 0.0,
        output_limit: float | None = None,
        integral_limit: float | None = None,
        derivative_tau: float = 0.0,
    ):
        if output_limit is not None and output_limit <= 0:
            raise ValueError(f"pid.output_limit: must be > 0, got {output_limit}")
        if integral_limit is not None and integral_limit < 0:
            raise ValueError(f"pid.integral_limit: must be >= 0, got {integral_limit}")
        if derivative_tau < 0:
            raise ValueError(f"pid.derivative_tau: must be >= 0, got {derivative_tau}")
        self.kp, self.ki, self.kd = kp, ki, kd
        self.output_limit, self.integral_limit, self.derivative_tau = output_limit, integral_limit, derivative_tau
        self.reset()

    def reset(self) -> None:
        self.integral = None
        self.derivative = None
        self._prev = None

    def update(self, error, dt: float):
        if not dt > 0:
            raise ValueError(f"pid.update: dt must be > 0 s, got {dt}")
        e = np.asarray(error, dtype=np.float64)
        if self.integral is None:
            self.integral, self.derivative = np.zeros_like(e), np.zeros_like(e)
        else:
            raw = (e - self._prev) / dt
            a = dt / (self.derivative_tau + dt)
            self.derivative = self.derivative + a * (raw - self.derivative)
        self._prev = e
        candidate = self.integral + e * dt
        if self.integral_limit is not None and self.ki != 0:
            candidate = np.clip(candidate, -self.integral_limit / abs(self.ki), self.integral_limit / abs(self.ki))
        u = self.kp * e + self.ki * candidate + self.kd * self.derivative
        if self.output_limit is not None:
            saturated = np.abs(u) > self.output_limit
            winding = saturated & (np.sign(e * self.ki) == np.sign(u))
            candidate = np.where(winding, self.integral, candidate)
            u = self.kp * e + self.ki * candidate + self.kd * self.derivative
            u = np.clip(u, -self.output_limit, self.output_limit)
        self.integral = candidate
        return float(u) if u.ndim == 0 else u
