"""The override loop: a policy's sticks -> RC_CHANNELS_OVERRIDE at a fixed rate, with the fail-safes.

The policy calls ``pilot.command(sticks)`` whenever perception produced an output (~8 Hz in the
thesis); the pilot sends an override every ``1 / rate_hz`` seconds (10-50 Hz) from the latest one:

========================  ============================================================================
condition                 what is sent
========================  ============================================================================
fresh command             its PWM (channel map: limits, trims, deadband, speed cap, slew limit)
no command for            neutral sticks (trims): ArduPilot's Loiter then brakes and holds position
``perception_timeout``
... and ``release_after`` RELEASE (0) on the mapped channels, three times, then nothing: the RC
more                      receiver (or ArduPilot's own RC fail-safe) has the vehicle again
no vehicle HEARTBEAT for  nothing (reported once as ``link_lost``); when heartbeats return
``link_timeout``          (``link_restored``) the rows above apply again, by the last command's age
exception or Ctrl-C in    neutral for ``abort_hold`` s, RELEASE, disarm if ``disarm_on_abort`` (never
the ``with`` block        forced: ArduCopter refuses it in the air, reported as ``disarm_failed``); the
                          exception propagates
========================  ============================================================================

Time comes from ``clock`` (``time.monotonic`` by default). For a lock-step simulation pass the
simulation clock and call ``tick()`` yourself instead of ``start()``: no decision then depends on
the wall clock. Each state change is appended to ``events`` and logged on the ``mavdeploy`` logger.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .channels import ChannelMap
from .link import CommandFailed, VehicleLink

log = logging.getLogger("mavdeploy")

IDLE, ACTIVE, NEUTRAL, RELEASED, LINK_LOST, ABORTED = "idle", "active", "neutral", "released", "link_lost", "aborted"
_RELEASE_REPEATS = 3


@dataclass(frozen=True)
class PilotConfig:
    rate_hz: float = 20.0
    perception_timeout: float = 0.5
    release_after: float = 1.0
    link_timeout: float = 3.0
    abort_hold: float = 0.3
    disarm_on_abort: bool = False

    def __post_init__(self):
        if not 10.0 <= self.rate_hz <= 50.0:
            raise ValueError(f"pilot.rate_hz: must be in [10, 50] Hz, got {self.rate_hz}")
        for name in ("perception_timeout", "release_after", "link_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"pilot.{name}: must be > 0 s, got {getattr(self, name)}")
        if self.abort_hold < 0:
            raise ValueError(f"pilot.abort_hold: must be >= 0 s, got {self.abort_hold}")


@dataclass(frozen=True)
class PilotEvent:
    t: float
    kind: str
    detail: str = ""


class Pilot:
    def __init__(
        self,
        link: VehicleLink,
        channel_map: ChannelMap,
        config: PilotConfig = PilotConfig(),
        clock: Callable[[], float] = time.monotonic,
    ):
        self.link, self.map, self.config, self.clock = link, channel_map, config, clock
        self.mode = IDLE
        self.events: list[PilotEvent] = []
        self.sent = 0
        self._sticks: np.ndarray | None = None
        self._cmd_at: float | None = None
        self._last_pwm: dict[int, float] | None = None
        self._last_tick: float | None = None
        self._releases_left = 0
        self._hb_seen: float | None = None  # the link's heartbeat stamp we last saw
        self._hb_at: float | None = None  # ... and when, on our clock
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ---- the policy's side ------------------------------------------------------------------
    def command(self, sticks, at: float | None = None) -> None:
        """The policy's latest output: (roll, pitch, throttle, yaw), each in [-1, 1]."""
        s = np.asarray(sticks, dtype=np.float64)
        if s.shape != (4,):
            raise ValueError(f"sticks: expected 4 values (roll, pitch, throttle, yaw), got shape {s.shape}")
        with self._lock:
            self._sticks, self._cmd_at = s.copy(), self.clock() if at is None else at

    # ---- one decision -----------------------------------------------------------------------
    def tick(self, now: float | None = None) -> list[int] | None:
        """Decide and send one override; returns the 18 fields sent, or None when silent."""
        now = self.clock() if now is None else now
        with self._lock:
            dt = 0.0 if self._last_tick is None else now - self._last_tick
            self._last_tick = now
            if self.mode == ABORTED:
                return None
            if not self._link_alive(now):
                return None
            if self._cmd_at is None:
                return None
            age, cfg = now - self._cmd_at, self.config
            if age <= cfg.perception_timeout:
                self._enter(ACTIVE, now)
                pwm = self.map.slewed(self.map.target_pwm(self._sticks), self._last_pwm, dt)
            elif age <= cfg.perception_timeout + cfg.release_after:
                self._enter(NEUTRAL, now, f"no policy output for {age:.2f} s")
                pwm = self.map.neutral()
            else:
                if self._enter(RELEASED, now):
                    self._releases_left = _RELEASE_REPEATS
                if self._releases_left <= 0:
                    return None
                self._releases_left -= 1
                self._last_pwm = None
                return self._send(None)
            self._last_pwm = pwm
            return self._send(pwm)

    def _link_alive(self, now: float) -> bool:
        stamp = self.link.state.heartbeat_at
        if stamp != self._hb_seen:
            self._hb_seen, self._hb_at = stamp, now
        if self._hb_at is None:
            self._hb_at = now
        if now - self._hb_at > self.config.link_timeout:
            self._enter(
                LINK_LOST, now, f"{self.link.connection}: no HEARTBEAT for {now - self._hb_at:.1f} s; overrides stopped"
            )
            return False
        if self.mode == LINK_LOST:  # heartbeats are back: decide afresh from the command's age
            self._enter(IDLE, now, "link_restored")
            self._last_pwm = None
        return True

    def _enter(self, mode: str, now: float, detail: str = "") -> bool:
        if mode == self.mode:
            return False
        self.mode = mode
        self.events.append(PilotEvent(now, detail if detail == "link_restored" else mode, detail))
        (log.warning if mode in (NEUTRAL, RELEASED, LINK_LOST, ABORTED) else log.info)(
            "pilot: %s%s", mode, f" ({detail})" if detail else ""
        )
        return True

    def _send(self, pwm: dict[int, float] | None) -> list[int] | None:
        fields = self.map.fields(pwm)
        try:
            self.link.send_override(fields)
        except OSError as e:
            log.warning("pilot: send failed: %s", e)
            return None
        self.sent += 1
        return fields

    # ---- running it -------------------------------------------------------------------------
    def start(self) -> Pilot:
        """Tick at ``rate_hz`` on a background thread (wall clock)."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mavdeploy-pilot", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        period = 1.0 / self.config.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.tick()
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind (a stalled host): do not burst to catch up
                next_t, delay = time.monotonic(), 0.0
            self._stop.wait(max(delay, 0.0))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
            self._thread = None

    def release(self) -> None:
        """Stop the loop, then give the channels back (RELEASE, three times)."""
        self.stop()
        for _ in range(_RELEASE_REPEATS):
            self._send(None)

    def abort(self, reason: str) -> None:
        """Neutral sticks, release, disarm if configured: the reaction to a failing policy."""
        self.stop()
        now = self.clock()
        with self._lock:
            self._enter(ABORTED, now, reason)
        if self.link.heartbeat_age() <= self.config.link_timeout:
            t_end = time.monotonic() + self.config.abort_hold
            while True:
                self._send(self.map.neutral())
                if time.monotonic() >= t_end:
                    break
                time.sleep(1.0 / self.config.rate_hz)
            for _ in range(_RELEASE_REPEATS):
                self._send(None)
            if self.config.disarm_on_abort:
                try:
                    self.link.disarm()
                    self.events.append(PilotEvent(self.clock(), "disarmed"))
                except CommandFailed as e:
                    self.events.append(PilotEvent(self.clock(), "disarm_failed", str(e)))
                    log.error("pilot: %s", e)

    def __enter__(self) -> Pilot:
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.release()
        else:
            self.abort("Ctrl-C" if issubclass(exc_type, KeyboardInterrupt) else f"{exc_type.__name__}: {exc}")
        return False
