"""The companion computer's MAVLink link to an ArduPilot vehicle (or the simulator), over pymavlink.

``VehicleLink("udpout:127.0.0.1:14550")`` takes any connection string pymavlink takes: ``udpin:`` /
``udpout:`` / ``tcp:`` / ``tcpin:`` host:port, or a serial device (``/dev/ttyACM0``) with ``baud``.
The same code talks to ``mavdeploy sim``, ArduPilot SITL and a flight controller.

- A background thread receives (telemetry into ``state``, acknowledgements) and sends our
  HEARTBEAT at 1 Hz; every send goes through one lock, so the rate loop, the heartbeat and
  commands never interleave their bytes or sequence numbers.
- ``connect`` waits for the vehicle's HEARTBEAT (a GCS's, with MAV_AUTOPILOT_INVALID, is ignored)
  and fails with one line naming the endpoint.
- ``set_mode`` / ``arm`` / ``disarm`` send COMMAND_LONG and return only once the vehicle both
  acknowledged (COMMAND_ACK ACCEPTED) and shows the new state in its HEARTBEAT; otherwise
  ``CommandFailed`` says which and why.
- ``source_system`` is our system id: ArduPilot takes RC_CHANNELS_OVERRIDE only from the GCS id its
  SYSID_MYGCS parameter names (255 by default), so the two must agree.
"""

from __future__ import annotations

import threading
import time

from .mavlink import mavlink, mavutil, modes_for
from .telemetry import Telemetry
from .tlog import TlogRecorder


class LinkError(RuntimeError):
    """The vehicle cannot be reached (or stopped answering); the message names the endpoint."""


class CommandFailed(LinkError):
    """A mode change, arming or disarming was rejected or not confirmed in time."""


def _result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry else str(result)


class VehicleLink:
    def __init__(
        self,
        connection: str,
        baud: int = 115200,
        source_system: int = 255,
        source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
        tlog: str | None = None,
        heartbeat_hz: float = 1.0,
    ):
        self.connection = connection
        self.baud, self.source_system, self.source_component = baud, source_system, source_component
        self.heartbeat_period = 1.0 / heartbeat_hz
        self.target_system: int | None = None
        self.target_component = 1
        self.mav_type: int | None = None
        self.modes: dict[str, int] = {}
        self._modes_by_number: dict[int, str] = {}
        self._state = Telemetry()
        self._acks: dict[int, tuple[int, float]] = {}
        self._params: dict[str, tuple[float, float]] = {}
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._tlog_path = tlog
        self.tlog: TlogRecorder | None = None
        self.conn = None

    # ---- lifetime ---------------------------------------------------------------------------
    def connect(self, timeout: float = 10.0) -> VehicleLink:
        """Open the endpoint, start heartbeats and wait for the vehicle's HEARTBEAT."""
        try:
            self.conn = mavutil.mavlink_connection(
                self.connection,
                baud=self.baud,
                source_system=self.source_system,
                source_component=self.source_component,
                autoreconnect=True,
            )
        except Exception as e:  # pymavlink raises OSError, serial.SerialException, ValueError...
            raise LinkError(f"{self.connection}: cannot open: {e}") from None
        if self._tlog_path:
            self.tlog = TlogRecorder(self._tlog_path)
            self.conn.mav.set_send_callback(self.tlog.record)
        self._thread = threading.Thread(target=self._io, name=f"mavlink-{self.connection}", daemon=True)
        self._thread.start()
        with self._cond:
            if not self._cond.wait_for(lambda: self._state.heartbeat_at is not None, timeout):
                self.close()
                raise LinkError(f"{self.connection}: no HEARTBEAT from a vehicle within {timeout:g} s")
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2)
        if self.tlog is not None:
            self.tlog.close()
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def __enter__(self):
        return self.connect() if self.conn is None else self

    def __exit__(self, *exc):
        self.close()

    # ---- state ------------------------------------------------------------------------------
    @property
    def state(self) -> Telemetry:
        with self._cond:
            return self._state

    def heartbeat_age(self) -> float:
        """Seconds since the vehicle's last HEARTBEAT (inf before the first)."""
        at = self.state.heartbeat_at
        return float("inf") if at is None else time.monotonic() - at

    # ---- commands ---------------------------------------------------------------------------
    def send_override(self, fields: list[int]) -> None:
        """One RC_CHANNELS_OVERRIDE with the 18 channel values (0 release, 65535 unchanged)."""
        self._send(self.conn.mav.rc_channels_override_send, self.target_system, self.target_component, *fields)

    def set_mode(self, name: str, timeout: float = 3.0) -> None:
        name = name.upper()
        if name not in self.modes:
            raise ValueError(f"mode {name!r}: not a mode of this vehicle; one of {', '.join(sorted(self.modes))}")
        number = self.modes[name]
        self._command(
            mavlink.MAV_CMD_DO_SET_MODE,
            (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number),
            lambda s: s.custom_mode == number,
            f"mode {name}",
            timeout,
        )

    def arm(self, timeout: float = 5.0) -> None:
        self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,), lambda s: s.armed, "arm", timeout)

    def disarm(self, timeout: float = 5.0, force: bool = False) -> None:
        self._command(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196 if force else 0), lambda s: not s.armed, "disarm", timeout
        )

    def read_param(self, name: str, timeout: float = 2.0) -> float:
        """A vehicle parameter (PARAM_REQUEST_READ -> PARAM_VALUE)."""
        t0 = time.monotonic()
        deadline = t0 + timeout
        while True:
            self._send(
                self.conn.mav.param_request_read_send, self.target_system, self.target_component, name.encode(), -1
            )
            with self._cond:
                got = self._cond.wait_for(
                    lambda: self._params.get(name, (0, -1.0))[1] >= t0, min(0.5, max(deadline - time.monotonic(), 0))
                )
                if got:
                    return self._params[name][0]
            if time.monotonic() >= deadline:
                raise LinkError(f"{self.connection}: parameter {name} not received within {timeout:g} s")

    def _command(self, command: int, params: tuple, confirmed, what: str, timeout: float) -> None:
        """Send until acknowledged (once a second), then wait for a HEARTBEAT showing the result."""
        first = time.monotonic()
        deadline = first + timeout
        args = list(params) + [0] * (7 - len(params))

        def acked():
            return self._acks.get(command, (None, -1.0))[1] >= first

        def done():
            return acked() and (
                self._acks[command][0] != mavlink.MAV_RESULT_ACCEPTED
                or (confirmed(self._state) and self._state.heartbeat_at >= first)
            )

        while True:
            with self._cond:
                resend = not acked() or self._acks[command][0] in (
                    mavlink.MAV_RESULT_IN_PROGRESS,
                    mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                )
            if resend:
                self._send(
                    self.conn.mav.command_long_send, self.target_system, self.target_component, command, 0, *args
                )
            with self._cond:
                self._cond.wait_for(done, min(1.0, max(deadline - time.monotonic(), 0)))
                if acked():
                    result = self._acks[command][0]
                    if result not in (
                        mavlink.MAV_RESULT_ACCEPTED,
                        mavlink.MAV_RESULT_IN_PROGRESS,
                        mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                    ):
                        raise CommandFailed(
                            f"{self.connection}: {what} rejected by the vehicle: {_result_name(result)}"
                        )
                    if done():
                        return
            if time.monotonic() >= deadline:
                raise CommandFailed(
                    f"{self.connection}: {what} not confirmed by COMMAND_ACK and HEARTBEAT within {timeout:g} s"
                )

    # ---- the io thread ----------------------------------------------------------------------
    def _send(self, fn, *args) -> None:
        with self._send_lock:
            fn(*args)

    def _send_heartbeat(self) -> None:
        self._send(
            self.conn.mav.heartbeat_send,
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink.MAV_STATE_ACTIVE,
        )

    def _io(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                try:
                    self._send_heartbeat()
                except OSError:
                    pass  # udpout before the peer exists, a serial hiccup: the next beat retries
                next_hb = now + self.heartbeat_period
            try:
                msg = self.conn.recv_match(blocking=True, timeout=min(0.05, max(next_hb - now, 0.001)))
            except (OSError, AttributeError):
                if self._stop.is_set():
                    return
                time.sleep(0.05)
                continue
            if msg is not None:
                self._receive(msg)

    def _receive(self, msg) -> None:
        if self.tlog is not None:
            self.tlog.record(msg)
        kind, now = msg.get_type(), time.monotonic()
        if kind == "HEARTBEAT":
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return  # another GCS or a companion, not the vehicle
            if self.target_system is None:
                self.target_system, self.target_component = msg.get_srcSystem(), msg.get_srcComponent()
                self.mav_type = msg.type
                self.modes = modes_for(msg.type)
                self._modes_by_number = {v: k for k, v in self.modes.items()}
            elif msg.get_srcSystem() != self.target_system:
                return
        elif self.target_system is not None and msg.get_srcSystem() != self.target_system:
            return
        with self._cond:
            if kind == "COMMAND_ACK":
                self._acks[msg.command] = (msg.result, now)
            elif kind == "PARAM_VALUE":
                self._params[msg.param_id] = (msg.param_value, now)
            else:
                self._state = self._state.updated(msg, now, self._modes_by_number)
            self._cond.notify_all()
