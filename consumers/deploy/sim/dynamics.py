"""Vehicle dynamics of the simulator: a Loiter-controlled quadrotor and a differential-drive car.

Pure state transitions: ``step(state, inputs, mode, armed, dt, rng) -> state``. ``inputs`` are the
pilot sticks decoded from RC exactly as ArduPilot reads them (``roll, pitch, throttle, yaw`` in
[-1, 1], deadzones removed, +pitch = nose up = backwards). Frame: local NED metres, yaw clockwise
from north. All randomness (gusts) comes from the ``rng`` passed in, so a seeded run is
bit-identical.

Copter (ArduCopter Loiter, simplified): sticks command a horizontal velocity up to
``loiter.speed`` in the yaw frame, tracked with a velocity loop whose acceleration is limited to
``loiter.accel_max`` and the lean-angle limit; with centred sticks it brakes to its stopping point
and holds it. The attitude follows the commanded lean angles with a first-order lag; acceleration
is ``g * tan(angle)`` minus linear drag. ALT_HOLD and STABILIZE map sticks to lean angles (no
position hold); in these four modes the throttle is a climb rate (mid stick holds altitude), yaw a
yaw rate. GUIDED and BRAKE ignore the sticks and hold position and altitude (no guided targets are
simulated); LAND descends at ``land_speed`` and disarms on touchdown.

Car (ArduRover, Tiny Car): throttle -> forward speed up to ``cruise_speed``, steering (``roll``
input, RC1) -> turn rate; the two wheel sides saturate at ``wheel_speed_max`` and follow their
set-points with a first-order lag and an acceleration limit. HOLD and LOITER stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .params import SimParams

G = 9.80665
COPTER_FLYING = {"LOITER", "POSHOLD", "GUIDED", "BRAKE", "ALT_HOLD", "STABILIZE", "LAND"}
COPTER_POSITION_HOLD = {"LOITER", "POSHOLD", "GUIDED", "BRAKE", "LAND"}
COPTER_STICKS = {"LOITER", "POSHOLD", "ALT_HOLD", "STABILIZE"}  # GUIDED, BRAKE, LAND ignore the sticks
CAR_DRIVING = {"MANUAL", "ACRO", "STEERING"}
CAR_STOPPED = {"HOLD", "LOITER"}


@dataclass(frozen=True)
class VehicleState:
    """Kinematic state in local NED (m, m/s, rad)."""

    t: float = 0.0
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    landed: bool = True
    hold: tuple[float, float] | None = None  # copter: Loiter's position target
    wheels: tuple[float, float] = (0.0, 0.0)  # car: left, right side speeds

    @property
    def speed(self) -> float:
        return math.hypot(self.vel[0], self.vel[1])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def copter_step(
    s: VehicleState, inp, mode: str, armed: bool, dt: float, p: SimParams, rng: np.random.Generator
) -> VehicleState:
    lp = p.loiter
    roll_in, pitch_in, thr_in, yaw_in = (float(x) for x in inp) if mode in COPTER_STICKS else (0.0,) * 4
    pos, vel = np.array(s.pos), np.array(s.vel)
    if s.landed and not (armed and mode in COPTER_STICKS and thr_in > 0):
        return replace(s, t=s.t + dt, vel=(0.0, 0.0, 0.0), roll=0.0, pitch=0.0, yaw_rate=0.0, landed=True, hold=None)
    cy, sy = math.cos(s.yaw), math.sin(s.yaw)
    to_ne = np.array([[cy, -sy], [sy, cy]])  # body (forward, right) -> (north, east)
    hold = s.hold
    amax = min(lp.accel_max, G * math.tan(math.radians(lp.angle_max)))
    if not armed:  # falls
        roll_d = pitch_d = 0.0
        climb_d, a_z_free = None, G
    elif mode in COPTER_POSITION_HOLD:
        stick = _clip_norm(np.array([-pitch_in, roll_in]), 1.0)
        if np.any(stick != 0):
            v_des = to_ne @ stick * lp.speed
            hold = None
        else:
            if hold is None:  # brake to the stopping point, then hold it
                vh = vel[:2]
                stop = pos[:2] + vh * (float(np.linalg.norm(vh)) / (2 * amax))
                hold = (float(stop[0]), float(stop[1]))
            v_des = _clip_norm(lp.position_gain * (np.array(hold) - pos[:2]), lp.speed)
        a_des = _clip_norm(lp.velocity_gain * (v_des - vel[:2]) + lp.drag * vel[:2], amax)
        fwd, right = to_ne.T @ a_des
        pitch_d, roll_d = -math.atan(fwd / G), math.atan(right / G)
        climb_d, a_z_free = None, None
    else:  # ALT_HOLD, STABILIZE: lean angles
        amax_rad = math.radians(lp.angle_max)
        roll_d, pitch_d = roll_in * amax_rad, pitch_in * amax_rad
        hold, climb_d, a_z_free = None, None, None
    if armed:
        if mode == "LAND":
            climb_d = -lp.land_speed
        else:
            climb_d = thr_in * (lp.climb_up if thr_in > 0 else lp.climb_down)
    alpha = 1.0 - math.exp(-dt / lp.attitude_tau)
    roll = s.roll + (roll_d - s.roll) * alpha
    pitch = s.pitch + (pitch_d - s.pitch) * alpha
    a_body = np.array([-G * math.tan(pitch), G * math.tan(roll)])
    a_h = to_ne @ a_body - lp.drag * vel[:2]
    if p.disturbance.gust_sigma > 0:
        a_h = a_h + rng.normal(0.0, p.disturbance.gust_sigma, 2)
    if a_z_free is not None:
        vz = vel[2] + a_z_free * dt
    else:
        vz_des = -climb_d
        vz = vel[2] + float(np.clip(vz_des - vel[2], -lp.accel_z * dt, lp.accel_z * dt))
    vel_h = vel[:2] + a_h * dt
    new_pos = pos + np.array([*(vel[:2] + vel_h) * 0.5 * dt, (vel[2] + vz) * 0.5 * dt])
    yaw_rate = yaw_in * math.radians(lp.yaw_rate) if armed else 0.0
    landed = False
    if new_pos[2] >= 0.0 and vz >= 0.0:  # touchdown (NED: down is positive)
        new_pos[2], vz, vel_h, landed = 0.0, 0.0, np.zeros(2), True
        roll = pitch = yaw_rate = 0.0
        hold = None
    return VehicleState(
        t=s.t + dt,
        pos=tuple(float(x) for x in new_pos),
        vel=(float(vel_h[0]), float(vel_h[1]), float(vz)),
        roll=roll,
        pitch=pitch,
        yaw=_wrap(s.yaw + yaw_rate * dt),
        yaw_rate=yaw_rate,
        landed=landed,
        hold=hold,
    )


def car_step(
    s: VehicleState, inp, mode: str, armed: bool, dt: float, p: SimParams, rng: np.random.Generator
) -> VehicleState:
    d = p.drive
    steer_in, _, thr_in, _ = (float(x) for x in inp)
    if armed and mode in CAR_DRIVING:
        v_des, w_des = thr_in * d.cruise_speed, steer_in * math.radians(d.turn_rate)
    else:
        v_des = w_des = 0.0
    half = d.track / 2
    set_l, set_r = v_des - w_des * half, v_des + w_des * half
    peak = max(abs(set_l), abs(set_r))
    if peak > d.wheel_speed_max:  # both sides scaled: the turn radius is kept
        set_l, set_r = set_l * d.wheel_speed_max / peak, set_r * d.wheel_speed_max / peak
    alpha = 1.0 - math.exp(-dt / d.speed_tau)
    wheels = []
    for cur, tgt in zip(s.wheels, (set_l, set_r)):
        dv = float(np.clip((tgt - cur) * alpha, -d.accel_max * dt, d.accel_max * dt))
        wheels.append(cur + dv)
    if p.disturbance.gust_sigma > 0 and armed:
        wheels = [w + float(n) * dt for w, n in zip(wheels, rng.normal(0.0, p.disturbance.gust_sigma, 2))]
    if not armed or mode in CAR_STOPPED:
        wheels = [0.0, 0.0] if not armed else wheels
    v = (wheels[0] + wheels[1]) / 2
    w = (wheels[1] - wheels[0]) / d.track
    yaw0 = s.yaw
    yaw1 = yaw0 + w * dt
    if abs(w) > 1e-9:  # exact arc
        dn = v / w * (math.sin(yaw1) - math.sin(yaw0))
        de = -v / w * (math.cos(yaw1) - math.cos(yaw0))
    else:
        dn, de = v * math.cos(yaw0) * dt, v * math.sin(yaw0) * dt
    pos = (s.pos[0] + dn, s.pos[1] + de, 0.0)
    return VehicleState(
        t=s.t + dt,
        pos=pos,
        vel=(v * math.cos(yaw1), v * math.sin(yaw1), 0.0),
        yaw=_wrap(yaw1),
        yaw_rate=w,
        landed=True,
        wheels=(wheels[0], wheels[1]),
    )


STEP = {"copter": copter_step, "car": car_step}
