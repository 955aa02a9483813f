"""A simulated ArduPilot vehicle on a real MAVLink 2 endpoint: the peer for tests and the closed loop.

It answers as ArduCopter (or ArduRover for the car) would, on any pymavlink endpoint
(``udpin:127.0.0.1:14550``, ``tcpin:127.0.0.1:5760``, ``udpout:...``):

- sends HEARTBEAT (1 Hz; MAV_TYPE_QUADROTOR or GROUND_ROVER, MAV_AUTOPILOT_ARDUPILOTMEGA, ArduPilot's
  custom mode numbers), SYS_STATUS (2 Hz), ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and
  RC_CHANNELS (``telemetry_hz``), all stamped with the simulation clock;
- handles COMMAND_LONG arm/disarm and DO_SET_MODE, SET_MODE, PARAM_REQUEST_LIST / _READ / PARAM_SET,
  MISSION_REQUEST_LIST, each answered with COMMAND_ACK / PARAM_VALUE / MISSION_COUNT;
- takes RC_CHANNELS_OVERRIDE only from SYSID_MYGCS (as ArduPilot does), per channel: 0 releases,
  65535 (channels 9-18: 0 or 65535) leaves it, 65534 releases channels 9-18; an override older than
  RC_OVERRIDE_TIME is dropped and the channel returns to its trim (there is no RC receiver, so
  Loiter holds).

Two clocks, one code path: ``step(dt)`` advances the simulation clock in lock-step (nothing depends on
the wall clock, so a seeded run with the same messages between steps is bit-identical; ``pump``
waits for a message to arrive first), and ``run()`` / ``start()`` steps it in real time.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..mavlink import COPTER_MODES, ROVER_MODES, mavlink, mavutil
from .dynamics import CAR_DRIVING, CAR_STOPPED, COPTER_FLYING, STEP, VehicleState
from .params import SimParams, load_params

EARTH_RADIUS = 6378137.0
_ARMABLE = {"copter": COPTER_FLYING - {"LAND"}, "car": CAR_DRIVING | CAR_STOPPED}
_SIMULATED = {"copter": COPTER_FLYING, "car": CAR_DRIVING | CAR_STOPPED}


class SimVehicle:
    """One simulated vehicle bound to one MAVLink endpoint."""

    def __init__(
        self,
        params: SimParams | str = "copter",
        endpoint: str = "udpin:127.0.0.1:14550",
        seed: int = 0,
        sysid: int = 1,
        compid: int = 1,
    ):
        self.params = params if isinstance(params, SimParams) else load_params(params)
        self.kind = self.params.vehicle.kind
        self.modes = COPTER_MODES if self.kind == "copter" else ROVER_MODES
        self.mav_type = mavlink.MAV_TYPE_QUADROTOR if self.kind == "copter" else mavlink.MAV_TYPE_GROUND_ROVER
        self.endpoint, self.sysid, self.compid = endpoint, sysid, compid
        self.rng = np.random.default_rng(seed)
        self.state = VehicleState()
        self.mode = "STABILIZE" if self.kind == "copter" else "MANUAL"
        self.armed = False
        rc = self.params.rc
        self.ap_params = {
            "SYSID_THISMAV": float(sysid),
            "SYSID_MYGCS": float(rc.sysid_mygcs),
            "RC_OVERRIDE_TIME": rc.override_time,
        }
        if self.kind == "copter":
            self.ap_params["LOIT_SPEED"] = self.params.loiter.speed * 100.0  # cm/s as ArduCopter
        else:
            self.ap_params["CRUISE_SPEED"] = self.params.drive.cruise_speed
        self._override: list[tuple[int, float] | None] = [None] * 18  # (pwm, sim time received)
        self.overrides_received = 0
        self.last_override_wall: float | None = None
        self.gcs_heartbeat_t: float | None = None  # sim time of the last GCS heartbeat
        self.gcs_heartbeats = 0
        self.heartbeats_sent = 0  # own HEARTBEATs sent (a lock-stepped caller waits for the next one)
        #: called as ``on_override(msg, wall_time)`` for every accepted RC_CHANNELS_OVERRIDE
        self.on_override: Callable | None = None
        self._next = {"HEARTBEAT": 0.0, "SYS_STATUS": 0.0, "TELEMETRY": 0.0}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()
        self.conn = mavutil.mavlink_connection(
            endpoint, source_system=sysid, source_component=compid, autoreconnect=True
        )

    # ---- the clocks -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.state.t

    def step(self, dt: float) -> VehicleState:
        """Handle every message already received, then advance the dynamics by ``dt`` seconds."""
        with self._lock:
            self._drain()
            hz = self.params.vehicle.physics_hz
            n = max(1, int(round(dt * hz)))
            h = dt / n
            step = STEP[self.kind]
            for _ in range(n):
                self.state = step(self.state, self.inputs(), self.mode, self.armed, h, self.params, self.rng)
                if self.kind == "copter" and self.armed and self.mode == "LAND" and self.state.landed:
                    self.armed = False  # ArduCopter disarms after landing
            self._emit_due()
            return self.state

    def pump(self, until: Callable[[], bool] | None = None, timeout: float = 1.0) -> bool:
        """Wait (wall clock) for messages and handle them without advancing the simulation clock,
        until ``until()`` is true (or one message arrived when ``until`` is None). Returns whether
        it was satisfied before ``timeout``."""
        deadline = time.monotonic() + timeout
        start = self.overrides_received, self._handled
        while True:
            with self._lock:
                self._drain()
            ok = until() if until is not None else (self.overrides_received, self._handled) != start
            left = deadline - time.monotonic()
            if ok or left <= 0:
                return ok
            self._wait_readable(min(left, 0.01))

    def run(self, duration: float | None = None, realtime: bool = True) -> None:
        """Step at ``physics_hz`` until ``stop()`` (or ``duration`` simulated seconds); in real time,
        a message wakes the loop at once, so an override is applied within one physics period."""
        h = 1.0 / self.params.vehicle.physics_hz
        t_end = None if duration is None else self.state.t + duration
        wall0, sim0 = time.monotonic(), self.state.t
        while not self._stop.is_set() and (t_end is None or self.state.t < t_end - 1e-12):
            if realtime:
                due = wall0 + (self.state.t + h - sim0)
                while (left := due - time.monotonic()) > 0 and not self._stop.is_set():
                    if self._wait_readable(left):
                        with self._lock:
                            self._drain()
            self.step(h)

    def start(self) -> SimVehicle:
        """Run in real time on a background thread (``stop()`` ends it)."""
        self._stop.clear()
        self._thread = threading.Thread(target=self.run, name=f"sim-vehicle-{self.endpoint}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None

    def close(self) -> None:
        self.stop()
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- RC ---------------------------------------------------------------------------------
    def channel_pwm(self, number: int) -> int:
        """The PWM ArduPilot would see on RC ``number`` now: a live override, else the trim."""
        ov = self._override[number - 1]
        if ov is not None and self.state.t - ov[1] <= self.ap_params["RC_OVERRIDE_TIME"] + 1e-9:
            return ov[0]
        return self.params.rc.pwm_trim

    def inputs(self) -> tuple[float, float, float, float]:
        """Pilot sticks (roll, pitch, throttle, yaw) decoded from RC 1-4 as ArduPilot does."""
        rc = self.params.rc
        out = []
        for ch in (1, 2, 3, 4):
            d = self.channel_pwm(ch) - rc.pwm_trim
            dz = rc.throttle_deadzone if ch == 3 else rc.deadzone
            if abs(d) <= dz:
                out.append(0.0)
                continue
            span = (rc.pwm_max - rc.pwm_trim) if d > 0 else (rc.pwm_trim - rc.pwm_min)
            out.append(float(np.clip((abs(d) - dz) / (span - dz), 0.0, 1.0)) * math.copysign(1.0, d))
        return tuple(out)

    # ---- incoming ---------------------------------------------------------------------------
    _handled = 0

    def _wait_readable(self, timeout: float) -> bool:
        fd = getattr(self.conn, "fd", None)
        if fd is None:
            time.sleep(timeout)
            return False
        try:
            return bool(select.select([fd], [], [], max(timeout, 0.0))[0])
        except (OSError, ValueError):
            time.sleep(timeout)
            return False

    def _drain(self) -> None:
        while True:
            try:
                msg = self.conn.recv_msg()
            except OSError:
                return
            if msg is None:
                return
            self._handled += 1
            self._handle(msg)

    def _for_me(self, msg) -> bool:
        return getattr(msg, "target_system", 0) in (0, self.sysid)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.get_srcSystem() != self.sysid:
                self.gcs_heartbeat_t = self.state.t
                self.gcs_heartbeats += 1
        elif kind == "RC_CHANNELS_OVERRIDE":
            if self._for_me(msg) and msg.get_srcSystem() == int(self.ap_params["SYSID_MYGCS"]):
                self._take_override(msg)
        elif kind == "COMMAND_LONG" and self._for_me(msg):
            self._command(msg)
        elif kind == "SET_MODE" and self._for_me(msg):
            self._set_mode(int(msg.custom_mode))
        elif kind == "PARAM_REQUEST_LIST" and self._for_me(msg):
            for i, name in enumerate(self.ap_params):
                self._send_param(name, i)
        elif kind == "PARAM_REQUEST_READ" and self._for_me(msg):
            names = list(self.ap_params)
            name = (
                msg.param_id
                if msg.param_index < 0
                else (names[msg.param_index] if msg.param_index < len(names) else None)
            )
            if name in self.ap_params:
                self._send_param(name, names.index(name))
        elif kind == "PARAM_SET" and self._for_me(msg):
            if msg.param_id in ("SYSID_MYGCS", "RC_OVERRIDE_TIME"):
                self.ap_params[msg.param_id] = float(msg.param_value)
            if msg.param_id in self.ap_params:  # ArduPilot answers with the value now in force
                self._send_param(msg.param_id, list(self.ap_params).index(msg.param_id))
        elif kind == "MISSION_REQUEST_LIST" and self._for_me(msg):
            self.conn.mav.mission_count_send(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0)
            )

    def _take_override(self, msg) -> None:
        for i in range(18):
            v = getattr(msg, f"chan{i + 1}_raw", 0 if i >= 8 else 65535)
            if i < 8:
                if v == 65535:
                    continue
                self._override[i] = None if v == 0 else (int(v), self.state.t)
            else:
                if v in (0, 65535):
                    continue
                self._override[i] = None if v == 65534 else (int(v), self.state.t)
        self.overrides_received += 1
        self.last_override_wall = time.perf_counter()
        if self.on_override is not None:
            self.on_override(msg, self.last_override_wall)

    def _command(self, msg) -> None:
        cmd, result = msg.command, mavlink.MAV_RESULT_UNSUPPORTED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm(msg.param1 >= 0.5, force=int(msg.param2) == 21196)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = self._set_mode(int(msg.param2), ack=False)
            else:
                result = mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = mavlink.MAV_RESULT_ACCEPTED  # rates are fixed by telemetry_hz; accepted as ArduPilot does
        self.conn.mav.command_ack_send(cmd, result)

    def _arm(self, arm: bool, force: bool) -> int:
        if arm:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if self.mode not in _ARMABLE[self.kind]:
                self._text(f"Arm: Mode not armable ({self.mode})")
                return mavlink.MAV_RESULT_FAILED
            self.armed = True
            return mavlink.MAV_RESULT_ACCEPTED
        if self.kind == "copter" and not self.state.landed and not force:
            self._text("Disarm: vehicle is flying (use force)")
            return mavlink.MAV_RESULT_FAILED
        self.armed = False
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_mode(self, number: int, ack: bool = True) -> int:
        names = {v: k for k, v in self.modes.items()}
        name = names.get(number)
        if name is None:
            result = mavlink.MAV_RESULT_FAILED
        elif name not in _SIMULATED[self.kind]:
            self._text(f"sim: mode {name} is not simulated")
            result = mavlink.MAV_RESULT_UNSUPPORTED
        else:
            if name != self.mode:
                self.mode = name
                self.state = replace(self.state, hold=None)
            result = mavlink.MAV_RESULT_ACCEPTED
        if ack:  # SET_MODE (message 11) is acknowledged as DO_SET_MODE by ArduPilot
            self.conn.mav.command_ack_send(mavlink.MAV_CMD_DO_SET_MODE, result)
        return result

    # ---- outgoing ---------------------------------------------------------------------------
    def _text(self, text: str) -> None:
        self.conn.mav.statustext_send(mavlink.MAV_SEVERITY_WARNING, text.encode()[:50])

    def _send_param(self, name: str, index: int) -> None:
        self.conn.mav.param_value_send(
            name.encode(), float(self.ap_params[name]), mavlink.MAV_PARAM_TYPE_REAL32, len(self.ap_params), index
        )

    def send_heartbeat(self) -> None:
        base = (
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        )
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.heartbeats_sent += 1
        self.conn.mav.heartbeat_send(
            self.mav_type, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.modes[self.mode], status
        )

    def _emit_due(self) -> None:
        t = self.state.t
        try:
            if t + 1e-9 >= self._next["HEARTBEAT"]:
                self._next["HEARTBEAT"] += 1.0
                self.send_heartbeat()
            if t + 1e-9 >= self._next["SYS_STATUS"]:
                self._next["SYS_STATUS"] += 0.5
                sensors = (
                    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
                )
                self.conn.mav.sys_status_send(
                    sensors, sensors, sensors, 100, 12600, 500 if self.armed else 0, 95, 0, 0, 0, 0, 0, 0
                )
            if t + 1e-9 >= self._next["TELEMETRY"]:
                self._next["TELEMETRY"] += 1.0 / self.params.vehicle.telemetry_hz
                self._send_telemetry()
        except OSError:  # udpout/tcp peer gone: the vehicle keeps flying, as a real one would
            pass

    def _send_telemetry(self) -> None:
        s, ms = self.state, int(self.state.t * 1000)
        self.conn.mav.attitude_send(ms, s.roll, s.pitch, s.yaw, 0.0, 0.0, s.yaw_rate)
        self.conn.mav.local_position_ned_send(ms, *s.pos, *s.vel)
        lat0, lon0, alt0 = self.params.vehicle.home
        lat = lat0 + math.degrees(s.pos[0] / EARTH_RADIUS)
        lon = lon0 + math.degrees(s.pos[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
        hdg = int(round(math.degrees(s.yaw) * 100)) % 36000
        self.conn.mav.global_position_int_send(
            ms,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round((alt0 - s.pos[2]) * 1000)),
            int(round(-s.pos[2] * 1000)),
            *(int(round(v * 100)) for v in s.vel),
            hdg,
        )
        self.conn.mav.rc_channels_send(ms, 18, *(self.channel_pwm(i) for i in range(1, 19)), 255)
