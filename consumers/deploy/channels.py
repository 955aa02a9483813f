"""Policy sticks -> RC PWM: the channel map, its limits, deadband, speed cap and slew limit.

A policy speaks in four normalised sticks, each in [-1, 1], with vehicle meaning:

- ``roll``: +1 moves right, ``pitch``: +1 moves forward, ``throttle``: +1 climbs (a rover: drives
  forward), ``yaw``: +1 turns clockwise seen from above (a rover: steers right).

ArduPilot's RC inputs are PWM microseconds around a trim; in Loiter, centred sticks hold position.
The ArduPilot default is that a *low* RC2 (pitch) pulse is nose-down, i.e. forward, so the copter
map reverses pitch. The flight controller ignores ``fc_deadzone`` us around the trim (RCn_DZ, THR_DZ)
and rescales the rest, so the map skips it: ``pwm = trim + sign(s) * (dz + |s| * (span - dz))`` with
``span = max - trim`` or ``trim - min``, after the policy-side deadband (``|s| < deadband`` is 0)
and the speed cap. A stick of ``s`` thus reaches the vehicle as exactly ``s`` of full scale.
The slew limit bounds the change of PWM per second; going to neutral in a fail-safe bypasses it
(Loiter brakes at once, which is the safe reaction).

The speed cap bounds the commanded speed, not the stick: the vehicle flies ``full_stick_speed``
(ArduCopter's LOIT_SPEED, ArduRover's CRUISE_SPEED) at full stick, so the norm of the speed axes
is clipped to ``max_speed / full_stick_speed``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .mavlink import RELEASE, UNCHANGED

AXES = ("roll", "pitch", "throttle", "yaw")
N_CHANNELS = 18  # RC_CHANNELS_OVERRIDE in MAVLink 2


@dataclass(frozen=True)
class Channel:
    """One RC channel fed by one policy axis."""

    number: int  # 1-based RC channel
    min: int = 1100
    trim: int = 1500
    max: int = 1900
    reversed: bool = False
    deadband: float = 0.0  # normalised stick units, applied before the map
    fc_deadzone: int = 0  # us the flight controller ignores around trim (RCn_DZ / THR_DZ)

    def __post_init__(self):
        if not 1 <= self.number <= N_CHANNELS:
            raise ValueError(f"channel.number: must be in 1..{N_CHANNELS}, got {self.number}")
        if not 800 <= self.min < self.trim < self.max <= 2200:
            raise ValueError(
                f"channel {self.number}: need 800 <= min < trim < max <= 2200, got {self.min}, {self.trim}, {self.max}"
            )
        if not 0.0 <= self.deadband < 1.0:
            raise ValueError(f"channel {self.number}: deadband must be in [0, 1), got {self.deadband}")
        if not 0 <= self.fc_deadzone < min(self.max - self.trim, self.trim - self.min):
            raise ValueError(
                f"channel {self.number}: fc_deadzone must be in [0, the smaller span), got {self.fc_deadzone}"
            )

    def pwm(self, stick: float) -> float:
        s = float(np.clip(stick, -1.0, 1.0))
        if abs(s) < self.deadband:
            s = 0.0
        if self.reversed:
            s = -s
        if s == 0:
            return float(self.trim)
        span = (self.max - self.trim) if s > 0 else (self.trim - self.min)
        return self.trim + np.sign(s) * (self.fc_deadzone + abs(s) * (span - self.fc_deadzone))


@dataclass(frozen=True)
class ChannelMap:
    """Which RC channel each axis drives, plus the speed cap and the slew limit."""

    channels: dict[str, Channel]
    speed_axes: tuple[str, ...] = ("roll", "pitch")
    max_speed: float | None = None  # m/s; None: no cap
    full_stick_speed: float = 5.0  # m/s the vehicle flies at full stick (LOIT_SPEED / 100)
    slew: float | None = 2000.0  # PWM us per second; None: unlimited
    _order: tuple[str, ...] = field(init=False, repr=False, default=())

    def __post_init__(self):
        unknown = set(self.channels) - set(AXES)
        if unknown:
            raise ValueError(f"channel map: unknown axes {sorted(unknown)}; axes are {AXES}")
        numbers = [c.number for c in self.channels.values()]
        if len(set(numbers)) != len(numbers):
            raise ValueError(f"channel map: two axes on one RC channel: {numbers}")
        if self.max_speed is not None and not self.max_speed > 0:
            raise ValueError(f"channel map: max_speed must be > 0, got {self.max_speed}")
        if not self.full_stick_speed > 0:
            raise ValueError(f"channel map: full_stick_speed must be > 0, got {self.full_stick_speed}")
        object.__setattr__(self, "_order", tuple(a for a in AXES if a in self.channels))

    @classmethod
    def copter(cls, **kw) -> ChannelMap:
        """ArduCopter's defaults: RCMAP 1 roll, 2 pitch (reversed), 3 throttle, 4 yaw; RCn_DZ 20 us,
        THR_DZ 100 us."""
        chans = {
            "roll": Channel(1, deadband=0.02, fc_deadzone=20),
            "pitch": Channel(2, reversed=True, deadband=0.02, fc_deadzone=20),
            "throttle": Channel(3, deadband=0.02, fc_deadzone=100),
            "yaw": Channel(4, deadband=0.02, fc_deadzone=20),
        }
        return cls(chans, **kw)

    @classmethod
    def rover(cls, **kw) -> ChannelMap:
        """ArduRover's defaults (1 steering <- yaw, 3 throttle; RC1_DZ 20 us, RC3_DZ 30 us); the speed
        axis is the throttle."""
        kw.setdefault("speed_axes", ("throttle",))
        kw.setdefault("full_stick_speed", 1.0)
        return cls(
            {"yaw": Channel(1, deadband=0.02, fc_deadzone=20), "throttle": Channel(3, deadband=0.02, fc_deadzone=30)},
            **kw,
        )

    def capped(self, sticks: np.ndarray) -> np.ndarray:
        """Sticks clipped to [-1, 1] with the speed axes' norm clipped to the speed cap."""
        s = np.clip(np.nan_to_num(np.asarray(sticks, dtype=np.float64), nan=0.0), -1.0, 1.0)
        if self.max_speed is not None:
            idx = [AXES.index(a) for a in self.speed_axes]
            norm = float(np.linalg.norm(s[idx]))
            limit = min(1.0, self.max_speed / self.full_stick_speed)
            if norm > limit:
                s[idx] *= limit / norm
        return s

    def target_pwm(self, sticks) -> dict[int, float]:
        """RC channel -> PWM for four sticks (roll, pitch, throttle, yaw) before the slew limit."""
        s = np.asarray(sticks, dtype=np.float64)
        if s.shape != (4,):
            raise ValueError(f"sticks: expected 4 values (roll, pitch, throttle, yaw), got shape {s.shape}")
        s = self.capped(s)
        return {self.channels[a].number: self.channels[a].pwm(s[AXES.index(a)]) for a in self._order}

    def neutral(self) -> dict[int, float]:
        return {c.number: float(c.trim) for c in self.channels.values()}

    def slewed(self, target: dict[int, float], previous: dict[int, float] | None, dt: float) -> dict[int, float]:
        """``target`` moved at most ``slew * dt`` from ``previous`` on each channel."""
        if previous is None or self.slew is None:
            return dict(target)
        step = self.slew * max(dt, 0.0)
        return {
            ch: float(np.clip(v, previous.get(ch, v) - step, previous.get(ch, v) + step)) for ch, v in target.items()
        }

    def fields(self, pwm: dict[int, float] | None) -> list[int]:
        """The 18 RC_CHANNELS_OVERRIDE values: mapped channels set (or RELEASE when ``pwm`` is
        None), every other channel UNCHANGED."""
        out = [UNCHANGED] * N_CHANNELS
        for c in self.channels.values():
            out[c.number - 1] = RELEASE if pwm is None else int(round(pwm[c.number]))
        return out
